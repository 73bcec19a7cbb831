"""The geometry the procedural motions are made of: rotations, smooth interpolation (minimum jerk,
monotone cubic), two-link inverse kinematics, and planar walking paths (Hermite curves, detours).

Pure functions of arrays, with no timeline or body state; :mod:`generation.data.procedural` builds
the task motions from them.
"""

from __future__ import annotations

import numpy as np

from zerowbc_envs.utils import rotations as rot


# --------------------------------------------------------------------------------------------
# Small math helpers.
def rot_x(a: np.ndarray) -> np.ndarray:
    return _principal_rotation(a, 1, 2)


def rot_y(a: np.ndarray) -> np.ndarray:
    return _principal_rotation(a, 2, 0)


def rot_z(a: np.ndarray) -> np.ndarray:
    return _principal_rotation(a, 0, 1)


def _principal_rotation(angle: np.ndarray, i: int, j: int) -> np.ndarray:
    """Rotations (..., 3, 3) by ``angle`` in the plane of axes i -> j (about the third, right-handed)."""
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    k = 3 - i - j
    out[..., k, k] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


_EYE3 = np.eye(3)


def axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) by ``angle`` about one fixed unit ``axis`` (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    angle = np.asarray(angle, dtype=float)[..., None, None]
    return _EYE3 + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def wrap(a: np.ndarray | float) -> np.ndarray | float:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def minjerk(u: np.ndarray) -> np.ndarray:
    """Minimum-jerk blend 10u^3 - 15u^4 + 6u^5 of u clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def planar(heading: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """Heading-frame vectors (fwd, left, up) (..., 3) to world (rotation about z)."""
    heading = np.asarray(heading, dtype=float)
    rel = np.broadcast_to(rel, np.broadcast_shapes(np.shape(rel), heading.shape + (3,)))
    return rot.rotate_z(rel, heading)


def keyframes(times: list[float] | np.ndarray, values: list | np.ndarray, t: np.ndarray) -> np.ndarray:
    """Monotone cubic (PCHIP) interpolation of keyframes, held constant outside them."""
    times = np.asarray(times, dtype=float)
    values = np.asarray(values, dtype=float)
    order = np.argsort(times, kind="stable")
    times, values = times[order], values[order]
    keep = np.concatenate(([True], np.diff(times) > 1e-9))
    times, values = times[keep], values[keep]
    if len(times) == 1:
        return np.broadcast_to(values[0], t.shape + values.shape[1:]).copy()
    return pchip(times, values, np.clip(t, times[0], times[-1]))


def pchip(x: np.ndarray, y: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """scipy's ``PchipInterpolator(x, y, axis=0)(xi)`` for increasing ``x`` (N,), ``y`` (N, ...), ``xi`` in range.

    The same Fritsch-Butland derivatives and one-sided end slopes, evaluated directly: scipy's
    input checks and set-up cost about four times the arithmetic for the few keys used here.
    """
    shape = y.shape[1:]
    y = y.reshape(len(x), -1)
    h = np.diff(x)[:, None]
    m = np.diff(y, axis=0) / h
    if len(x) == 2:
        d = np.concatenate((m, m))
    else:
        d = np.zeros_like(y)
        sign = np.sign(m)
        flat = (sign[1:] != sign[:-1]) | (m[1:] == 0) | (m[:-1] == 0)
        w1, w2 = 2 * h[1:] + h[:-1], h[1:] + 2 * h[:-1]
        with np.errstate(divide="ignore", invalid="ignore"):
            mean = (w1 / m[:-1] + w2 / m[1:]) / (w1 + w2)
            d[1:-1] = np.where(flat, 0.0, 1.0 / mean)
        d[0] = _pchip_end(h[0], h[1], m[0], m[1])
        d[-1] = _pchip_end(h[-1], h[-2], m[-1], m[-2])
    k = np.clip(np.searchsorted(x, xi, side="right") - 1, 0, len(x) - 2)
    dx = h[k]
    u = (xi - x[k])[:, None]
    t = (d[k] + d[k + 1] - 2 * m[k]) / dx
    c0, c1 = t / dx, (m[k] - d[k]) / dx - t
    out = ((c0 * u + c1) * u + d[k]) * u + y[k]
    return out.reshape(np.shape(xi) + shape)


def _pchip_end(h0: np.ndarray, h1: np.ndarray, m0: np.ndarray, m1: np.ndarray) -> np.ndarray:
    """One-sided three-point end slope, kept shape-preserving (scipy's ``_edge_case``)."""
    d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    d = np.where(np.sign(d) != np.sign(m0), 0.0, d)
    return np.where((np.sign(m0) != np.sign(m1)) & (np.abs(d) > 3 * np.abs(m0)), 3 * m0, d)


def _frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Orthonormal frames (..., 3, 3) with columns: a, b made orthogonal to a, their cross product."""
    e1 = unit(a)
    e2 = unit(b - np.sum(b * e1, axis=-1, keepdims=True) * e1)
    return np.stack((e1, e2, np.cross(e1, e2)), axis=-1)


def two_link_ik(upper: np.ndarray, lower: np.ndarray, hinge: np.ndarray, target: np.ndarray,
                pole: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Analytic two-link IK in the parent frame of the chain's root joint.

    upper, lower: (3,) rest offsets root->middle and middle->end; hinge: (3,) unit axis of the
    middle joint in the upper link's frame, positive rotation = flexion. target: (T, 3) end
    position relative to the root joint; pole: (T, 3) direction the middle joint should point to.
    Returns the root joint's rotation (T, 3, 3) and the hinge angle (T,) (clamped to >= 0, the
    chain straight when the target is out of reach).
    """
    w_par = (lower @ hinge) * hinge
    w_perp = lower - w_par
    p, q = upper @ w_perp, upper @ np.cross(hinge, w_perp)
    m, phi = np.hypot(p, q), np.arctan2(q, p)
    dist2 = np.sum(target * target, axis=-1)
    want = (dist2 - upper @ upper - lower @ lower) / 2 - upper @ w_par
    theta = np.maximum(phi + np.arccos(np.clip(want / m, -1.0, 1.0)), 0.0)
    bent = upper + np.einsum("tij,j->ti", axis_rotation(hinge, theta), lower)
    hinge_target = np.cross(pole, target)
    fallback = np.linalg.norm(hinge_target, axis=-1) < 1e-9
    hinge_target[fallback] = hinge
    rotation = _frame(target, hinge_target) @ np.swapaxes(_frame(bent, np.broadcast_to(hinge, bent.shape)), -1, -2)
    return rotation, theta


# --------------------------------------------------------------------------------------------
# Paths.
class Path:
    """A planar curve resampled every centimetre of arc length; heading unwrapped along it."""

    def __init__(self, points: np.ndarray, tangents: np.ndarray | None = None) -> None:
        """``points`` (N, 2) densely along the curve; ``tangents`` (N, 2) its derivative there (estimated
        from the points when None)."""
        points = np.asarray(points, dtype=float)
        if tangents is None:
            tangents = np.gradient(points, axis=0)
        seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
        keep = np.concatenate(([True], seg > 1e-9))
        points, tangents = points[keep], np.asarray(tangents, dtype=float)[keep]
        s = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))))
        self.length = float(s[-1])
        count = max(2, int(np.ceil(self.length / 0.01)) + 1)
        self.s = np.linspace(0.0, self.length, count)
        self.xy = np.stack([np.interp(self.s, s, points[:, i]) for i in range(2)], axis=1)
        headings = np.unwrap(np.arctan2(tangents[:, 1], tangents[:, 0]))
        self.headings = np.interp(self.s, s, headings)

    def point(self, s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        return np.stack([np.interp(s, self.s, self.xy[:, i]) for i in range(2)], axis=-1)

    def heading(self, s: np.ndarray) -> np.ndarray:
        return np.interp(np.asarray(s, dtype=float), self.s, self.headings)

    def left(self, s: np.ndarray) -> np.ndarray:
        h = self.heading(s)
        return np.stack((-np.sin(h), np.cos(h)), axis=-1)

    def forward(self, s: np.ndarray) -> np.ndarray:
        h = self.heading(s)
        return np.stack((np.cos(h), np.sin(h)), axis=-1)

    def distance_to(self, xy: np.ndarray) -> float:
        return float(np.min(np.linalg.norm(self.xy - np.asarray(xy), axis=1)))


def hermite_path(points: list[np.ndarray], headings: list[float | None], stiffness: float = 1.0) -> Path:
    """Cubic Hermite curve through ``points`` with unit tangents along ``headings`` (None: Catmull-Rom)."""
    pts = [np.asarray(p, dtype=float) for p in points]
    dirs = []
    for i, h in enumerate(headings):
        if h is None:
            d = pts[min(i + 1, len(pts) - 1)] - pts[max(i - 1, 0)]
            dirs.append(unit(d))
        else:
            dirs.append(np.array([np.cos(h), np.sin(h)]))
    u = np.linspace(0.0, 1.0, 400)[:, None]
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    d00, d10, d01, d11 = 6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, -6 * u**2 + 6 * u, 3 * u**2 - 2 * u
    curve, slope = [pts[0][None]], [dirs[0][None]]
    for i in range(len(pts) - 1):
        m = stiffness * np.linalg.norm(pts[i + 1] - pts[i])
        curve.append((h00 * pts[i] + h10 * m * dirs[i] + h01 * pts[i + 1] + h11 * m * dirs[i + 1])[1:])
        slope.append((d00 * pts[i] + d10 * m * dirs[i] + d01 * pts[i + 1] + d11 * m * dirs[i + 1])[1:])
    return Path(np.concatenate(curve), np.concatenate(slope))


def plan_path(start_xy: np.ndarray, start_heading: float, goal_xy: np.ndarray, goal_heading: float | None = None,
              ) -> Path:
    """A smooth path leaving along the current heading and arriving at the goal along ``goal_heading``
    (the chord direction when None)."""
    chord = np.asarray(goal_xy, dtype=float) - np.asarray(start_xy, dtype=float)
    if goal_heading is None:
        goal_heading = float(np.arctan2(chord[1], chord[0]))
    return hermite_path([start_xy, goal_xy], [start_heading, goal_heading], stiffness=1.0)


def plan_detour(start_xy: np.ndarray, start_heading: float, goal_xy: np.ndarray, obstacle_xy: np.ndarray,
                radius: float, clearance: float, side: float) -> Path:
    """A path to the goal that passes the obstacle (a disc of ``radius``) on ``side`` (+1 left of the
    start-goal line, -1 right) with at least ``clearance`` between the path and the disc."""
    start_xy, goal_xy, obstacle_xy = (np.asarray(v, dtype=float) for v in (start_xy, goal_xy, obstacle_xy))
    line = unit(goal_xy - start_xy)
    normal = np.array([-line[1], line[0]]) * side
    line_heading = float(np.arctan2(line[1], line[0]))
    offset = radius + clearance
    for _ in range(8):
        via = obstacle_xy + normal * offset
        path = hermite_path([start_xy, via, goal_xy], [start_heading, line_heading, line_heading], stiffness=0.9)
        gap = path.distance_to(obstacle_xy) - radius
        if gap >= clearance - 1e-3:
            return path
        offset += clearance - gap + 0.02
    return path
