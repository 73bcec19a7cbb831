"""The generation server's FastAPI application: ``GET /healthz`` and ``POST /v1/generate``.

    app = create_app(ServerSettings("checkpoints/generator_tiny_cpu"))
    uvicorn.run(app, host="127.0.0.1", port=8000)                      # or `zerowbc serve`

``/v1/generate`` takes multipart/form-data: ``image`` (PNG or JPEG file), ``instruction`` (text),
optional ``max_tokens`` (int) and ``retarget`` (bool), and answers the SMPL motion (``pose``,
``trans``, ``fps``, ``num_frames``), the motion ``tokens``, ``timings_ms`` and, with retarget, the G1
clip as a base64 .npz (``clip_npz_b64``). Every error is ``{"error": "<one line>"}`` (README.md).

The model is loaded once, in the lifespan. Generation is CPU-bound and the model is not made for
concurrent calls: it runs in a worker thread behind a one-slot limiter, so requests queue in
arrival order without holding threads and the event loop keeps answering (health checks, refusals).
"""

from __future__ import annotations

import base64
import functools
import logging
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Annotated

import anyio
from fastapi import FastAPI, File, Form, Request, UploadFile
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from PIL import Image
from starlette.exceptions import HTTPException
from starlette.responses import JSONResponse

from generation.server.images import ImageRejected, check_content_type, decode_image
from generation.server.limits import BodyLimitMiddleware, RateLimiter, RateLimitMiddleware, error_response
from generation.server.service import GenerationError, GenerationService, InstructionError, clip_npz_bytes
from generation.server.settings import ServerSettings

__all__ = ["ServerSettings", "create_app"]

logger = logging.getLogger(__name__)
GENERATE_PATH = "/v1/generate"


def _hints(settings: ServerSettings) -> dict[str, str]:
    """What to do about each form field, appended to its validation error."""
    return {
        "image": "send the egocentric camera frame as a PNG or JPEG file part named 'image'",
        "instruction": f"send a text field 'instruction' of 1 to {settings.max_instruction_chars} characters",
        "max_tokens": f"give an integer from 1 to {settings.max_tokens_cap}, or leave it out",
        "retarget": "give true or false",
    }


def _validation_line(error: RequestValidationError, hints: dict[str, str]) -> str:
    parts = []
    for item in error.errors():
        field = str(item.get("loc", ("body", "?"))[-1])
        what = f"missing form field {field!r}" if item.get("type") == "missing" else \
            f"form field {field!r}: {item.get('msg', 'invalid value')}"
        parts.append(f"{what}; {hints.get(field, 'see the API in generation/server/README.md')}")
    return "; ".join(parts) or "invalid request; see the API in generation/server/README.md"


def _add_error_handlers(app: FastAPI, settings: ServerSettings) -> None:
    hints = _hints(settings)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, error: RequestValidationError) -> JSONResponse:
        return error_response(422, _validation_line(error, hints))

    @app.exception_handler(HTTPException)
    async def http_error(request: Request, error: HTTPException) -> JSONResponse:
        message = str(error.detail)
        if error.status_code in (404, 405):
            message = (f"{message}: {request.method} {request.url.path}; the server answers GET /healthz and "
                       f"POST {GENERATE_PATH}")
        return error_response(error.status_code, message, headers=error.headers)

    @app.exception_handler(Exception)
    async def internal_error(request: Request, error: Exception) -> JSONResponse:
        logger.error("unhandled error on %s", request.url.path, exc_info=error)
        return error_response(500, f"internal server error ({type(error).__name__}); see the server log")


async def _read_image(upload: UploadFile, settings: ServerSettings) -> tuple[Image.Image, float]:
    """The decoded RGB image and the milliseconds its checks and decoding took."""
    start = time.perf_counter()
    check_content_type(upload.content_type)
    data = await upload.read(settings.max_image_bytes + 1)  # never more than the limit in memory
    if len(data) > settings.max_image_bytes:
        raise ImageRejected(413, f"the image file is over {settings.max_image_bytes} bytes; send a smaller "
                                 f"PNG or JPEG (the limit is set by --max-image-bytes)")
    image = await run_in_threadpool(decode_image, data, settings.max_image_side)  # Pillow, off the event loop
    return image, (time.perf_counter() - start) * 1000.0


def create_app(settings: ServerSettings, service: GenerationService | None = None) -> FastAPI:
    """The application for ``settings``; ``service``: an already loaded one (else the lifespan loads it)."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.service = service if service is not None else \
            await anyio.to_thread.run_sync(GenerationService, settings)
        app.state.worker = anyio.CapacityLimiter(1)  # one generation at a time; the others wait in order
        app.state.started = time.monotonic()
        yield

    app = FastAPI(title="ZeroWBC generation server", version="1", lifespan=lifespan)
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    if settings.rate_limited:  # added last, so it runs first: a refused client costs no body parsing
        app.add_middleware(RateLimitMiddleware, limiter=RateLimiter(settings.rate_per_s, settings.rate_burst),
                           paths=(GENERATE_PATH,))
    _add_error_handlers(app, settings)
    hints = _hints(settings)

    @app.get("/healthz")
    async def healthz(request: Request) -> dict:
        state = request.app.state
        return {"status": "ok", "model": state.service.name, "uptime_s": round(time.monotonic() - state.started, 3),
                "max_tokens": settings.max_tokens_cap, "retarget": settings.allow_retarget}

    @app.post(GENERATE_PATH)
    async def generate(
        request: Request,
        image: Annotated[UploadFile, File(description="egocentric camera frame, PNG or JPEG")],
        instruction: Annotated[str, Form()],
        max_tokens: Annotated[int | None, Form()] = None,
        retarget: Annotated[bool, Form()] = False,
    ) -> JSONResponse:
        # The annotations are strings (postponed evaluation), resolved in this module's globals: limits
        # that come from ``settings`` are checked here rather than as Form(max_length=...) constraints.
        received = time.perf_counter()
        state = request.app.state
        text = instruction.strip()
        if not text or len(instruction) > settings.max_instruction_chars:
            what = "is blank" if not text else f"has {len(instruction)} characters"
            return error_response(422, f"form field 'instruction' {what}; {hints['instruction']}")
        if max_tokens is not None and not 1 <= max_tokens <= settings.max_tokens_cap:
            return error_response(422, f"form field 'max_tokens' is {max_tokens}; {hints['max_tokens']}")
        if retarget and not settings.allow_retarget:
            return error_response(403, "this server does not retarget (started with --no-retarget); send "
                                       "retarget=false and retarget the motion on the robot side")
        try:
            picture, decode_ms = await _read_image(image, settings)
        except ImageRejected as rejected:
            return error_response(rejected.status, rejected.message)
        queued = time.perf_counter()
        run = functools.partial(state.service.run, picture, text, max_tokens, retarget)
        try:
            result = await anyio.to_thread.run_sync(run, limiter=state.worker)
        except InstructionError as error:
            return error_response(422, f"form field 'instruction' is refused: {error}; send plain text")
        except GenerationError as error:
            logger.error("%s", error, exc_info=error)
            return error_response(500, f"{error}; see the server log")
        encoding = time.perf_counter()
        work_ms = sum(result.timings_ms.values())
        timings = {"decode_image": decode_ms, "queue": max(0.0, (encoding - queued) * 1000.0 - work_ms),
                   **result.timings_ms}
        body = {"fps": float(result.motion.fps), "num_frames": result.motion.num_frames,
                "pose": result.motion.pose.tolist(), "trans": result.motion.trans.tolist(),
                "tokens": result.codes.tolist(), "ended": result.ended, "timings_ms": timings}
        if result.clip is not None:
            body["clip_npz_b64"] = base64.b64encode(clip_npz_bytes(result.clip)).decode("ascii")
        # encoding: lists, .npz and base64; total: the handler, image read to body built (the JSON text
        # itself, the upload's parsing and the network are what the client sees as transmission).
        timings["encoding"] = (time.perf_counter() - encoding) * 1000.0
        timings["total"] = (time.perf_counter() - received) * 1000.0
        return JSONResponse(body)  # a ready Response skips FastAPI's slow per-float jsonable_encoder

    return app
