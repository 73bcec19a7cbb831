"""Generation through the HTTP server, as the robot does: its client sends the chest-camera image.

The robot keeps the tracking policy and the retargeting; the server returns the SMPL motion and
its tokens (:mod:`generation.server`). Timing: the server's generation and decoding, and the
transmission (round trip minus the server's handler time).
"""

from __future__ import annotations

import numpy as np

from generation.data.samples import encode_png
from generation.pipeline.trial import Generated, GenerateFn


def remote_generation(url: str, timeout_s: float = 60.0) -> GenerateFn:
    from generation.server.client import GenerationClient

    client = GenerationClient(url, timeout_s=timeout_s)

    def generate(image: np.ndarray | None, instruction: str, max_tokens: int | None) -> Generated:
        if image is None:
            raise ValueError("the generation server takes an image; run text-only generation in-process")
        reply = client.generate(encode_png(image), instruction, max_tokens=max_tokens)
        timings = reply.server_timings_ms
        return Generated(reply.motion, list(reply.tokens),
                         {"transmission": reply.transmission_ms / 1e3, "generation": timings["generation"] / 1e3,
                          "decoding": timings["decoding"] / 1e3})

    return generate
