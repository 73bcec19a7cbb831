"""Templated task instructions with paraphrases, filled from a :class:`Scene`.

Every task has several phrasings; :func:`paraphrases` lists all of them for a scene and
:func:`instruction` draws one. Relative directions and distances are read from the start view
(as the egocentric camera sees the scene), distances rounded to half metres.
:func:`placement_phrase` says in the same words where the prop and the goal are, for the
placement-aware evaluator's texts (an instruction rarely says it; the image always shows it).
"""

from __future__ import annotations

import numpy as np

from generation.data.scene import Scene

OBJECT_NOUNS = {
    "sofa": ("sofa", "couch"),
    "chair": ("chair",),
    "ball": ("ball", "football"),
    "box": ("box", "cardboard box"),
    "obstacle": ("obstacle", "block"),
}

TEMPLATES: dict[str, tuple[str, ...]] = {
    "navigate_object": (
        "walk to the {color} {noun}",
        "go to the {color} {noun}",
        "walk over to the {noun} {direction}",
        "approach the {color} {noun} and stop in front of it",
        "head towards the {color} {noun}",
    ),
    "navigate_marker": (
        "walk to the {marker} marker",
        "go to the {marker} spot on the floor {direction}",
        "walk about {distance} {direction}",
        "walk to the {marker} mark about {distance} away",
    ),
    "avoid_obstacle": (
        "walk around the {color} {noun}",
        "go around the {noun} in front of you and keep walking",
        "avoid the {color} {noun} and walk past it",
        "walk past the {noun} without touching it",
        "step around the {color} {noun} ahead",
    ),
    "kick_ball": (
        "walk to the {color} {noun} and kick it",
        "kick the {color} {noun}",
        "go and kick the {noun} {direction}",
        "approach the {noun} and kick it with your {side} foot",
        "give the {color} {noun} a kick with your {side} foot",
    ),
    "sit": (
        "sit down on the {color} {noun}",
        "go and sit on the {noun}",
        "walk to the {noun} and take a seat",
        "have a seat on the {color} {noun}",
        "sit on the {noun} {direction}",
    ),
    "carry_box": (
        "pick up the {color} {noun} and put it on the {marker} marker",
        "carry the {noun} to the {marker} spot",
        "move the {color} {noun} onto the {marker} marker",
        "lift the {noun} and carry it to the {marker} mark on the floor",
        "bring the {color} {noun} over to the {marker} marker",
    ),
    "idle": (
        "stand still",
        "stay where you are",
        "wait here for a moment",
        "stand and relax",
        "just stand there",
    ),
    "arm_raise": (
        "raise your {arm} {style}",
        "lift your {arm} {style}",
        "put your {arm} up {style}",
        "hold your {arm} up {style} and then lower {pronoun}",
    ),
    "wave": (
        "wave your {side} hand",
        "wave hello with your {side} hand",
        "give a wave with your {side} hand",
        "say hi by waving your {side} hand",
    ),
    "turn_in_place": (
        "turn {turn}",
        "turn {degrees} degrees to the {way}",
        "turn to your {way} on the spot",
        "rotate in place to the {way}",
    ),
}
STYLE_PHRASES = {"forward": "in front of you", "sideways": "out to the side", "overhead": "above your head"}


def _relative(scene: Scene, xy: np.ndarray) -> tuple[float, float]:
    """Distance (m) and bearing (rad, positive left) of a point from the start pose."""
    d = np.asarray(xy, dtype=float) - scene.start.xy
    bearing = np.arctan2(d[1], d[0]) - scene.start.yaw
    return float(np.linalg.norm(d)), float((bearing + np.pi) % (2 * np.pi) - np.pi)


def direction_phrase(bearing: float) -> str:
    degrees = np.rad2deg(bearing)
    side = "left" if degrees > 0 else "right"
    if abs(degrees) < 10:
        return "straight ahead"
    if abs(degrees) < 25:
        return f"slightly to your {side}"
    return f"ahead on your {side}"


def distance_phrase(distance: float) -> str:
    half_metres = max(1, int(round(2 * distance)))
    value = half_metres / 2
    text = f"{value:g}"
    return f"{text} metre" if value == 1 else f"{text} metres"


def _fields(scene: Scene) -> dict[str, str]:
    fields = {"color": scene.color, "marker": scene.target_color}
    point = scene.object_pose.xy if scene.object_pose is not None else scene.target
    if point is not None:
        distance, bearing = _relative(scene, point)
        fields["direction"] = direction_phrase(bearing)
        fields["distance"] = distance_phrase(distance)
    if scene.side:
        fields["side"] = scene.side
        fields["arm"] = "arms" if scene.side == "both" else f"{scene.side} arm"
        fields["pronoun"] = "them" if scene.side == "both" else "it"
    if scene.style:
        fields["style"] = STYLE_PHRASES[scene.style]
    if scene.task == "turn_in_place":
        degrees = abs(np.rad2deg(scene.turn_angle))
        way = "left" if scene.turn_angle > 0 else "right"
        fields["way"] = way
        fields["degrees"] = str(int(45 * round(degrees / 45)))
        fields["turn"] = "around" if degrees > 150 else way
    return fields


def paraphrases(scene: Scene) -> list[str]:
    """Every templated phrasing of the scene's instruction, filled in."""
    key = scene.task
    if key == "navigate":
        key = "navigate_marker" if scene.object_kind == "none" else "navigate_object"
    fields = _fields(scene)
    nouns = OBJECT_NOUNS.get(scene.object_kind, ("",))
    out = []
    for i, template in enumerate(TEMPLATES[key]):
        text = template.format(noun=nouns[i % len(nouns)], **fields)
        out.append(" ".join(text.split()))
    return out


def instruction(scene: Scene, rng: np.random.Generator) -> str:
    """One phrasing of the scene's instruction, drawn with ``rng``."""
    options = paraphrases(scene)
    return options[int(rng.integers(len(options)))]


def _place(scene: Scene, xy) -> str:
    distance, bearing = _relative(scene, xy)
    return f"{distance_phrase(distance)} away {direction_phrase(bearing)}"


def _obstacle_side(scene: Scene) -> str:
    """Which hand the obstacle is on while passing it: the walker detours to the far side of the straight
    line (generation.data.procedural's avoid). '' within 5 cm of the line, where it picks a side at random."""
    line = scene.target_xy - scene.start.xy
    offset = scene.object_pose.xy - scene.start.xy
    lateral = float(line[0] * offset[1] - line[1] * offset[0]) / float(np.linalg.norm(line))
    if abs(lateral) <= 0.05:
        return ""
    return "left" if lateral > 0 else "right"


def placement_phrase(scene: Scene) -> str:
    """Where the task's prop and goal are, from the start view: "the sofa is 2.5 metres away slightly to
    your left". '' for tasks without a place (standing, arm motions, turns)."""
    parts = []
    if scene.object_pose is not None:
        noun = OBJECT_NOUNS[scene.object_kind][0]
        parts.append(f"the {noun} is {_place(scene, scene.object_pose.xy)}")
    if scene.task == "avoid_obstacle":
        side = _obstacle_side(scene)
        if side:
            parts.append(f"keep it on your {side}")
        parts.append(f"stop {_place(scene, scene.target_xy)}")
    elif scene.task == "carry_box":
        parts.append(f"put it down {_place(scene, scene.target_xy)}")
    elif scene.task == "navigate" and scene.object_pose is None:
        parts.append(f"the goal is {_place(scene, scene.target_xy)}")
    return ", ".join(parts)
