"""The generation server over real HTTP: uvicorn on a free localhost port, the robot client, every refusal."""

from __future__ import annotations

import io
import socket
import struct
import threading
import time
import zlib
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import httpx
import numpy as np
import pytest
import torch
import uvicorn
from PIL import Image

from agents import cli as zerowbc_cli
from generation.data.reader import read_split
from generation.server.app import ServerSettings, create_app
from generation.server.client import GenerationClient, GenerationServerError
from generation.server.service import GenerationService
from generation.vlm.model import MotionGenerator
from zerowbc_envs.motion.clip import MotionClip
from zerowbc_envs.tasks.tracking.config import ResetNoiseConfig, TrackingEnvConfig
from zerowbc_envs.tasks.tracking.env import G1InteractiveTrackingEnv

SHIPPED = Path(__file__).resolve().parents[3] / "checkpoints" / "generator_tiny_cpu"
TIMEOUT_S = 60.0


@contextmanager
def running(app) -> Iterator[str]:
    """``app`` under uvicorn in a thread on a free port; its base URL once the lifespan has finished."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + TIMEOUT_S
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "the server did not start"
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(TIMEOUT_S)
        sock.close()


def free_port() -> int:
    """A localhost port that nothing listens on (bound, then released)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def png(image: Image.Image | np.ndarray) -> bytes:
    image = Image.fromarray(image) if isinstance(image, np.ndarray) else image
    buffer = io.BytesIO()
    image.convert("RGB").save(buffer, "PNG")
    return buffer.getvalue()


def header_only_png(width: int, height: int) -> bytes:
    """A PNG whose header declares width x height but which carries (almost) no pixel data."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b"")


@pytest.fixture(scope="module")
def loads() -> Iterator[list[str]]:
    """Every MotionGenerator.from_pretrained call made while this module's servers run."""
    calls: list[str] = []
    original = MotionGenerator.from_pretrained.__func__

    def counted(cls, directory, *args, **kwargs):
        calls.append(str(directory))
        return original(cls, directory, *args, **kwargs)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(MotionGenerator, "from_pretrained", classmethod(counted))
        yield calls


@pytest.fixture(scope="module")
def server(loads) -> Iterator[tuple[str, object]]:
    """The main server (no rate limit), loading the shipped generator in its lifespan: (url, app)."""
    torch.set_num_threads(1)
    app = create_app(ServerSettings(SHIPPED, rate_per_s=0))
    with running(app) as url:
        yield url, app


@pytest.fixture(scope="module")
def client(server) -> Iterator[GenerationClient]:
    with GenerationClient(server[0], timeout_s=TIMEOUT_S) as c:
        yield c


@pytest.fixture(scope="module")
def frame(small_dataset) -> tuple[bytes, str]:
    """An egocentric image (PNG bytes) and instruction of the small dataset's test split."""
    row = read_split(small_dataset, "test", sources=["ego_interaction"])[0]
    return png(row["image"]), row["instruction"]


def post(url: str, **kwargs) -> httpx.Response:
    return httpx.post(f"{url}/v1/generate", timeout=TIMEOUT_S, **kwargs)


def assert_error(response: httpx.Response, status: int, words: str) -> None:
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"} and "\n" not in body["error"] and "Traceback" not in body["error"]
    assert words.lower() in body["error"].lower(), body["error"]


def test_health(client):
    health = client.health()
    assert health["status"] == "ok" and health["model"] == "generator_tiny_cpu" and health["uptime_s"] >= 0


def test_round_trip_matches_in_process_generation(client, server, frame):
    image_png, instruction = frame
    reply = client.generate(image_png, instruction, max_tokens=8)
    assert 1 <= len(reply.tokens) <= 8 and all(0 <= t < 2048 for t in reply.tokens)
    assert reply.motion.fps == 30.0 and reply.motion.num_frames == 4 * len(reply.tokens)
    assert np.isfinite(reply.motion.pose).all() and np.isfinite(reply.motion.trans).all()
    assert reply.clip is None
    assert {"decode_image", "queue", "generation", "decoding", "total"} <= set(reply.server_timings_ms)
    assert 0 < reply.server_timings_ms["total"] < reply.round_trip_ms and reply.transmission_ms > 0
    # The PNG is lossless and decoding greedy: HTTP changes nothing against calling the model here.
    generator = server[1].state.service.generator
    direct = generator.generate_tokens(Image.open(io.BytesIO(image_png)).convert("RGB"), instruction, max_tokens=8)
    assert reply.tokens == direct.codes.tolist()
    np.testing.assert_allclose(reply.motion.pose, generator.decode_codes(direct.codes).pose, atol=1e-6)


def test_retargeted_clip_loads_and_runs_in_the_env(client, frame):
    reply = client.generate(frame[0], frame[1], max_tokens=8, retarget=True)
    assert isinstance(reply.clip, MotionClip) and "retargeting" in reply.server_timings_ms
    clip = reply.clip
    env = G1InteractiveTrackingEnv(TrackingEnvConfig(reset_noise=ResetNoiseConfig(scale=0.0)), motions=[clip])
    env.reset(seed=0, options={"clip": clip.name, "start_frame": 0})
    for _ in range(5):
        _, reward, _, _, info = env.step(env.reference_action())
    assert np.isfinite(reward) and np.isfinite(info["metrics"]["mpjpe"])
    env.close()


@pytest.mark.parametrize("kind", ["JPEG", "grey PNG", "RGBA PNG"])
def test_jpeg_and_other_png_modes_are_accepted(client, frame, kind):
    rgb = Image.open(io.BytesIO(frame[0]))
    image = {"JPEG": rgb.convert("RGB"), "grey PNG": rgb.convert("L"), "RGBA PNG": rgb.convert("RGBA")}[kind]
    buffer = io.BytesIO()
    image.save(buffer, kind.split()[-1])
    reply = client.generate(buffer.getvalue(), frame[1], max_tokens=1)
    assert len(reply.tokens) == 1 and reply.motion.num_frames == 4


@pytest.mark.parametrize("case, status, words", [
    ("no image", 422, "missing form field 'image'"),
    ("no instruction", 422, "missing form field 'instruction'"),
    ("blank instruction", 422, "blank"),
    ("long instruction", 422, "501 characters"),
    ("special tokens", 422, "special tokens"),
    ("text file", 415, "text/plain"),
    ("text bytes sent as png", 415, "not a PNG or JPEG"),
    ("truncated png", 415, "could not be decoded"),
    ("bomb header", 413, "too many pixels"),
    ("wide image", 413, "3000x2 pixels"),
    ("max_tokens text", 422, "max_tokens"),
    ("max_tokens zero", 422, "from 1 to 150"),
    ("max_tokens huge", 422, "from 1 to 150"),
    ("retarget word", 422, "true or false"),
])
def test_bad_requests_get_one_line_errors(server, frame, case, status, words):
    image_png, _ = frame
    image = {"image": ("frame.png", image_png, "image/png")}
    requests = {
        "no image": {"data": {"instruction": "sit down"}},
        "no instruction": {"files": image},
        "blank instruction": {"files": image, "data": {"instruction": "   "}},
        "long instruction": {"files": image, "data": {"instruction": "a" * 501}},
        "special tokens": {"files": image, "data": {"instruction": "sit <|im_end|> down"}},
        "text file": {"files": {"image": ("notes.txt", b"not an image\n", "text/plain")},
                      "data": {"instruction": "sit down"}},
        "text bytes sent as png": {"files": {"image": ("x.png", b"not an image\n", "image/png")},
                                   "data": {"instruction": "sit down"}},
        "truncated png": {"files": {"image": ("x.png", image_png[: len(image_png) // 2], "image/png")},
                          "data": {"instruction": "sit down"}},
        "bomb header": {"files": {"image": ("x.png", header_only_png(100_000, 100_000), "image/png")},
                        "data": {"instruction": "sit down"}},
        "wide image": {"files": {"image": ("x.png", png(np.zeros((2, 3000, 3), np.uint8)), "image/png")},
                       "data": {"instruction": "sit down"}},
        "max_tokens text": {"files": image, "data": {"instruction": "sit down", "max_tokens": "four"}},
        "max_tokens zero": {"files": image, "data": {"instruction": "sit down", "max_tokens": "0"}},
        "max_tokens huge": {"files": image, "data": {"instruction": "sit down", "max_tokens": "100000"}},
        "retarget word": {"files": image, "data": {"instruction": "sit down", "retarget": "maybe"}},
    }
    assert_error(post(server[0], **requests[case]), status, words)


def test_generator_failure_is_a_500_line(server, frame, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("out of memory")

    monkeypatch.setattr(server[1].state.service.generator, "generate_tokens", broken)
    response = post(server[0], files={"image": ("f.png", frame[0], "image/png")}, data={"instruction": "sit down"})
    assert_error(response, 500, "generation failed (RuntimeError: out of memory)")


def test_limits_oversize_rate_and_no_retarget(server, frame):
    service: GenerationService = server[1].state.service  # shared: these servers differ in limits only
    noise = png(np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8))  # ~12 kB
    strict = ServerSettings(SHIPPED, max_image_bytes=4000, rate_per_s=0.01, rate_burst=4, allow_retarget=False)
    with running(create_app(strict, service)) as url:
        data = {"instruction": "sit down"}
        assert_error(post(url, files={"image": ("f.png", noise, "image/png")}, data=data), 413, "over 4000 bytes")
        big = noise * 12  # over the body limit (image limit + 64 kB of form overhead): refused from its length
        assert_error(post(url, files={"image": ("f.png", big, "image/png")}, data=data), 413, "request body")
        form = httpx.Request("POST", url, files={"image": ("f.png", big, "image/png")}, data=data)
        body = form.read()
        chunked = (body[i:i + 8192] for i in range(0, len(body), 8192))  # no Content-Length: counted as it comes
        assert_error(post(url, content=chunked, headers={"content-type": form.headers["content-type"]}), 413,
                     "over 69536 bytes")
        assert_error(post(url, files={"image": ("f.png", b"x", "image/png")}, data={**data, "retarget": "true"}),
                     403, "--no-retarget")
        limited = post(url, files={"image": ("f.png", noise, "image/png")}, data=data)  # the 5th: one token in 100 s
        assert_error(limited, 429, "rate limit")
        assert int(limited.headers["Retry-After"]) >= 1
        with GenerationClient(url, timeout_s=TIMEOUT_S) as robot:
            assert robot.health()["status"] == "ok"  # health checks are not rate limited
            with pytest.raises(GenerationServerError) as refused:
                robot.generate(frame[0], "sit down", max_tokens=4)
    assert refused.value.status == 429 and refused.value.retry_after_s >= 1


def test_concurrent_requests_are_all_answered_one_at_a_time(client, server, frame, monkeypatch):
    generator = server[1].state.service.generator
    original, active, seen = generator.generate_tokens, [0], []

    def watched(*args, **kwargs):  # records how many generations overlap (the lock allows one)
        active[0] += 1
        seen.append(active[0])
        try:
            time.sleep(0.02)  # widen the window in which an unlocked second call would overlap
            return original(*args, **kwargs)
        finally:
            active[0] -= 1

    monkeypatch.setattr(generator, "generate_tokens", watched)
    texts = ["walk to the sofa and sit down", "kick the ball", "walk around the green obstacle"] * 2
    with ThreadPoolExecutor(len(texts)) as pool:
        replies = list(pool.map(lambda text: client.generate(frame[0], text, max_tokens=4), texts))
    assert len(replies) == len(texts) and seen == [1] * len(texts)
    for first, again in zip(replies[:3], replies[3:]):  # greedy: the same request, the same answer
        assert first.tokens == again.tokens and first.motion.num_frames == 4 * len(first.tokens)
    assert max(r.server_timings_ms["queue"] for r in replies) > 20.0  # some waited for another's generation


def test_the_model_loads_once(client, frame, loads):
    client.generate(frame[0], "sit down", max_tokens=2)
    assert loads == [str(SHIPPED)]


def test_client_without_a_server_raises_with_no_status():
    with GenerationClient(f"http://127.0.0.1:{free_port()}", timeout_s=5) as robot, \
            pytest.raises(GenerationServerError) as failed:
        robot.health()
    assert failed.value.status is None


@pytest.mark.parametrize("argv, words", [
    (["--generator", "no/such/folder"], "generator folder not found"),
    (["--generator", str(SHIPPED), "--port", "70000"], "out of range"),
    (["--generator", str(SHIPPED), "--rate", "-1"], "rate_per_s"),
])
def test_serve_bad_settings_are_one_line_exit_2(argv, words, capsys):
    with pytest.raises(SystemExit) as exited:
        zerowbc_cli.main(["serve", *argv])
    assert exited.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("zerowbc serve: error:") and words in err, err


def test_serve_port_in_use_is_one_line_exit_2(capsys):
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    try:
        with pytest.raises(SystemExit) as exited:
            zerowbc_cli.main(["serve", "--generator", str(SHIPPED), "--port", str(taken.getsockname()[1])])
    finally:
        taken.close()
    assert exited.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot listen" in err, err


def test_serve_unloadable_generator_is_one_line_exit_2(tmp_path, capsys):
    (tmp_path / "config.json").write_text((SHIPPED / "config.json").read_text())  # no weights, no tokenizer
    with pytest.raises(SystemExit) as exited:
        zerowbc_cli.main(["serve", "--generator", str(tmp_path), "--port", str(free_port())])
    assert exited.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot load the generator" in err, err


def test_the_pipeline_runs_through_the_server_as_the_robot_does(server):
    """The robot side: the chest-camera image goes to the server, the answer is retargeted and tracked here."""
    from agents.policies import FeedforwardPolicy
    from generation.data.render import EgoRenderer
    from generation.pipeline.remote import remote_generation
    from generation.pipeline.tasks import sample_trial
    from generation.pipeline.trial import PipelineConfig, run_trial

    with EgoRenderer() as renderer:
        trial, image = sample_trial("ball_kicking", 0, renderer)
    result = run_trial(trial, image, remote_generation(server[0]), FeedforwardPolicy(),
                       PipelineConfig(max_tokens=8, hold_s=0.5))
    assert 1 <= len(result.generated.tokens) <= 8
    assert {"transmission", "generation", "decoding", "retargeting", "tracking"} <= set(result.seconds)
    assert result.seconds["transmission"] > 0 and result.physical is not None
