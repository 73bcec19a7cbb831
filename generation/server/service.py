"""GenerationService: the loaded generator (and retargeter) behind one lock, timing each stage.

The model is loaded once, when the service is built; :meth:`run` is thread-safe (one request at a
time: the model and the mink IK keep state per call and are not made for concurrent use), so the
server may call it from worker threads.
"""

from __future__ import annotations

import io
import logging
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from PIL import Image

from generation.server.settings import ServerSettings
from generation.smpl.motion import SMPLMotion
from generation.vlm.loading import load_generator
from zerowbc_envs.motion.clip import MotionClip

logger = logging.getLogger(__name__)
CLIP_NAME = "generated"


class InstructionError(ValueError):
    """An instruction the prompt template refuses (special tokens, too long): the caller's input."""


class GenerationError(RuntimeError):
    """The generator, the decoder or the retargeter failed on valid input: the server's fault."""


@dataclass
class GenerationResult:
    codes: np.ndarray  # (N,) int64 motion codes
    motion: SMPLMotion  # 4N frames at 30 fps
    clip: MotionClip | None  # the retargeted G1 clip, when asked
    ended: bool  # the generator emitted <motion_end> (False: the token cap stopped it)
    timings_ms: dict[str, float] = field(default_factory=dict)  # generation, decoding[, retargeting]


def clip_npz_bytes(clip: MotionClip) -> bytes:
    """The clip as the .npz that ``MotionClip.save`` writes, in memory."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **clip.to_arrays())
    return buffer.getvalue()


class GenerationService:
    """One motion generator of either kind (and a Retargeter when retargeting is allowed), loaded at construction."""

    def __init__(self, settings: ServerSettings) -> None:
        start = time.perf_counter()
        self.settings = settings
        self.generator = load_generator(settings.generator, device=settings.device)
        self.retargeter = None
        if settings.allow_retarget:
            from generation.retarget.ik import Retargeter  # mink and the G1 model: only when used
            from generation.retarget.mapping import RetargetConfig

            # The pelvis path unscaled, as the pipeline retargets for scenes (generation.pipeline.trial):
            # the generated motion's world positions are where the robot must go.
            self.retargeter = Retargeter(RetargetConfig(root_horizontal_scale=1.0))
        self.default_max_tokens = min(self.generator.settings.max_tokens, settings.max_tokens_cap)
        self._lock = threading.Lock()
        logger.info("loaded generator %s in %.1f s", settings.generator, time.perf_counter() - start)

    @property
    def name(self) -> str:
        return self.settings.model_name

    def run(self, image: Image.Image, instruction: str, max_tokens: int | None = None,
            retarget: bool = False) -> GenerationResult:
        """Codes, motion and (with ``retarget``) clip for one image and instruction; greedy decoding."""
        if retarget and self.retargeter is None:
            raise ValueError("this service was built without retargeting")
        with self._lock:
            try:
                self.generator.sample(instruction)  # the prompt's checks, before any work
            except ValueError as error:
                raise InstructionError(str(error)) from None
            timings: dict[str, float] = {}
            start = time.perf_counter()
            try:
                answer = self.generator.generate_tokens(image, instruction, max_tokens=max_tokens or
                                                        self.default_max_tokens)
                timings["generation"] = _ms_since(start)
                start = time.perf_counter()
                motion = self.generator.decode_codes(answer.codes, text=instruction)
                motion.name = CLIP_NAME
                timings["decoding"] = _ms_since(start)
            except Exception as error:
                raise GenerationError(f"generation failed ({type(error).__name__}: {error})") from error
            clip = None
            if retarget:
                start = time.perf_counter()
                try:
                    clip = self.retargeter.retarget(motion).clip
                except Exception as error:
                    raise GenerationError(f"retargeting failed ({type(error).__name__}: {error})") from error
                clip.name = CLIP_NAME
                timings["retargeting"] = _ms_since(start)
        return GenerationResult(answer.codes, motion, clip, bool(answer.ended), timings)


def _ms_since(start: float) -> float:
    return (time.perf_counter() - start) * 1000.0
