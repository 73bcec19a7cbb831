"""The robot-side client of the generation server (synchronous httpx; no server dependencies).

    client = GenerationClient("http://192.168.123.10:8000", timeout_s=5.0)
    client.health()                                          # {"status": "ok", "model": ..., "uptime_s": ...}
    reply = client.generate(png_bytes, "walk to the sofa and sit down", max_tokens=4, retarget=True)
    reply.motion, reply.clip, reply.tokens, reply.round_trip_ms, reply.transmission_ms

Any refusal or failure of the server is a :class:`GenerationServerError` carrying the HTTP status
and the server's one-line message (``status`` None when no HTTP answer came: refused, timed out).
"""

from __future__ import annotations

import base64
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from generation.smpl.motion import SMPLMotion
from zerowbc_envs.motion.clip import MotionClip

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
JPEG_MAGIC = b"\xff\xd8\xff"


class GenerationServerError(RuntimeError):
    """The server refused or failed a request: ``status`` (None without an HTTP answer), ``message``."""

    def __init__(self, status: int | None, message: str, retry_after_s: float | None = None) -> None:
        super().__init__(f"{status or 'no answer'}: {message}")
        self.status = status
        self.message = message
        self.retry_after_s = retry_after_s  # from a 429's Retry-After


@dataclass
class GenerationReply:
    """One generated motion, with where the time went."""

    motion: SMPLMotion  # (T, 66) pose, (T, 3) trans at 30 fps; T = 4 * len(tokens)
    tokens: list[int]
    clip: MotionClip | None  # the G1 clip, when asked with retarget=True
    ended: bool  # the generator ended the motion itself (False: max_tokens cut it)
    server_timings_ms: dict[str, float]  # decode_image, queue, generation, decoding[, retargeting], encoding, total
    round_trip_ms: float  # request sent to answer received, on this side

    @property
    def transmission_ms(self) -> float:
        """Round trip minus the server's handler time: network, upload parsing, JSON encoding."""
        return self.round_trip_ms - self.server_timings_ms.get("total", 0.0)


def _content_type(data: bytes) -> str:
    if data.startswith(PNG_MAGIC):
        return "image/png"
    if data.startswith(JPEG_MAGIC):
        return "image/jpeg"
    return "application/octet-stream"  # the server decides (and refuses what is not PNG/JPEG)


def _error_message(response: httpx.Response) -> str:
    try:
        doc = response.json()
    except ValueError:
        doc = None
    if isinstance(doc, dict) and isinstance(doc.get("error"), str):
        return doc["error"]
    return f"{response.reason_phrase or 'error'}: {response.text[:200]}"


def _load_clip(encoded: str) -> MotionClip:
    """The base64 .npz through MotionClip's own reader (sizes checked, no pickle); it reads files only."""
    data = base64.b64decode(encoded, validate=True)
    with tempfile.TemporaryDirectory(prefix="zerowbc-clip-") as folder:
        path = Path(folder) / "generated.npz"  # the stem becomes the clip's name
        path.write_bytes(data)
        return MotionClip.load(path)


class GenerationClient:
    """A connection to one generation server; keeps its HTTP connections alive between calls. One client
    may be shared by threads (httpx.Client is thread-safe); the server answers them one at a time."""

    def __init__(self, base_url: str, timeout_s: float = 10.0) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        self.base_url = base_url.rstrip("/")
        self._http = httpx.Client(base_url=self.base_url, timeout=timeout_s)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> GenerationClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        try:
            response = self._http.request(method, path, **kwargs)
        except httpx.HTTPError as error:  # connection refused, reset, timed out
            raise GenerationServerError(None, f"{type(error).__name__} talking to {self.base_url}{path}: "
                                              f"{error}") from error
        if response.status_code != 200:
            retry = response.headers.get("Retry-After")
            raise GenerationServerError(response.status_code, _error_message(response),
                                        retry_after_s=float(retry) if retry and retry.isdigit() else None)
        return response

    def health(self) -> dict[str, Any]:
        return self._request("GET", "/healthz").json()

    def generate(self, image_png_bytes: bytes, instruction: str, max_tokens: int | None = None,
                 retarget: bool = False) -> GenerationReply:
        """One motion for a camera frame (PNG or JPEG bytes) and an instruction."""
        data = {"instruction": instruction, "retarget": "true" if retarget else "false"}
        if max_tokens is not None:
            data["max_tokens"] = str(int(max_tokens))
        files = {"image": ("frame", image_png_bytes, _content_type(image_png_bytes))}
        start = time.perf_counter()
        response = self._request("POST", "/v1/generate", data=data, files=files)
        round_trip_ms = (time.perf_counter() - start) * 1000.0
        doc = response.json()
        motion = SMPLMotion(fps=float(doc["fps"]), pose=np.asarray(doc["pose"], dtype=np.float64).reshape(-1, 66),
                            trans=np.asarray(doc["trans"], dtype=np.float64).reshape(-1, 3), text=instruction,
                            name="generated")
        clip = _load_clip(doc["clip_npz_b64"]) if doc.get("clip_npz_b64") else None
        return GenerationReply(motion=motion, tokens=[int(t) for t in doc["tokens"]], clip=clip,
                               ended=bool(doc.get("ended", True)), server_timings_ms=dict(doc["timings_ms"]),
                               round_trip_ms=round_trip_ms)
