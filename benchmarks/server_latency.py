"""Generation server latency on this machine, beside the paper's numbers, and a load test.

Starts ``zerowbc serve`` (generation.server.cli) as a subprocess on a free localhost port, rate
limit off, one torch thread, and talks to it with the robot client (generation.server.client):

(a) one request with 4 motion tokens and one with a full sequence (until ``<motion_end>`` or the
    150-token cap), each with retargeting, broken down into transmission (client round trip minus
    the server's handler time: upload, multipart parsing, JSON encoding, network), image decoding,
    generation, VQ-VAE decoding and G1 retargeting; median of ``--repeats`` after one warm-up.
    The paper: about 300 ms for 4 motion tokens (Qwen2.5-VL-3B, RTX 4090, its short-horizon mode),
    about 400 ms end to end with transmission, decoding and retargeting. Here the 4 tokens are a
    fresh answer (prefill included) of the tiny CPU generator.
(b) a load test: ``--clients`` threads, each with its own client, sending ``--requests`` requests
    (4 tokens + retargeting, the robot's short-horizon request) at once; every request must be
    answered 200 (or an explicit 429) and none lost; p50/p90/p99/max latency and throughput.

    .venv/bin/python benchmarks/server_latency.py [--generator checkpoints/generator_tiny_cpu] [--dataset DIR]
    .venv/bin/python benchmarks/server_latency.py --quick      # one repeat, 2 clients x 2 requests

Without ``--dataset`` the image and instruction are one rendered egocentric sample (240x320).
Exits 1 when a load-test request was lost or failed.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import platform
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from generation.server.client import GenerationClient, GenerationReply, GenerationServerError

ROOT = Path(__file__).resolve().parents[1]
PAPER_MS = {"generation": 300.0, "end to end": 400.0}  # 4 motion tokens, Qwen2.5-VL-3B on an RTX 4090
STAGES = ("transmission", "decode_image", "queue", "generation", "decoding", "retargeting", "encoding", "total")
START_TIMEOUT_S = 120.0


def machine() -> str:
    model = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{model}, {os.cpu_count()} cores ({usable} usable), Python {platform.python_version()}, {platform.system()}"


def sample_frame(dataset: str | None) -> tuple[bytes, str]:
    """PNG bytes and instruction: the dataset's first ego_interaction test row, or one rendered sample."""
    if dataset:
        from generation.data.reader import read_split

        row = read_split(dataset, "test", sources=["ego_interaction"])[0]
        buffer = io.BytesIO()
        row["image"].convert("RGB").save(buffer, "PNG")
        return buffer.getvalue(), row["instruction"]
    from generation.data.camera import nominal_chest_camera
    from generation.data.render import EgoRenderer
    from generation.data.samples import SampleOptions, make_sample

    size = (240, 320)
    with EgoRenderer(size) as renderer:
        record = make_sample("ego_interaction", 0, SampleOptions(seed=0, image_size=size,
                                                                 camera=nominal_chest_camera()), renderer)
    return record["image"]["bytes"], record["instruction"]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_server(generator: str, port: int, log: Path) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "generation.server.cli", "-q", "--generator", generator, "--host", "127.0.0.1",
               "--port", str(port), "--rate", "0", "--torch-threads", "1"]
    with log.open("wb") as handle:
        return subprocess.Popen(command, cwd=ROOT, env=env, stdout=handle, stderr=subprocess.STDOUT)


def wait_healthy(client: GenerationClient, process: subprocess.Popen, log: Path) -> dict:
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        try:
            return client.health()
        except GenerationServerError:
            if process.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"the server did not start:\n{log.read_text()[-2000:]}") from None
            time.sleep(0.2)


def breakdown(reply: GenerationReply, call_ms: float) -> dict[str, float]:
    row = {stage: reply.server_timings_ms.get(stage, 0.0) for stage in STAGES}
    row["transmission"] = reply.transmission_ms
    row["round trip"] = reply.round_trip_ms
    row["client parsing"] = call_ms - reply.round_trip_ms
    row["end to end"] = call_ms
    return row


def timed_request(client: GenerationClient, image: bytes, text: str, max_tokens: int | None
                  ) -> tuple[GenerationReply, dict[str, float]]:
    start = time.perf_counter()
    reply = client.generate(image, text, max_tokens=max_tokens, retarget=True)
    return reply, breakdown(reply, (time.perf_counter() - start) * 1000.0)


def latency_table(client: GenerationClient, image: bytes, text: str, repeats: int) -> tuple[str, list[dict]]:
    columns = {}
    for label, max_tokens in (("4 tokens", 4), ("full sequence", None)):
        timed_request(client, image, text, max_tokens)  # warm-up
        runs = [timed_request(client, image, text, max_tokens) for _ in range(repeats)]
        tokens = len(runs[-1][0].tokens)
        columns[f"{label} ({tokens} tokens, {4 * tokens} frames)"] = {
            key: statistics.median(r[1][key] for r in runs) for key in runs[0][1]}
    names = {"transmission": "transmission (round trip − server)", "decode_image": "image decode",
             "queue": "queue", "generation": "generation", "decoding": "decoding (VQ-VAE)",
             "retargeting": "retargeting (G1 IK)", "encoding": "response encoding (lists, .npz, base64)",
             "total": "server handler total",
             "round trip": "round trip (client)", "client parsing": "client parsing (JSON, clip .npz)",
             "end to end": "end to end (client call)"}
    lines = [f"| stage (median of {repeats}, ms) | " + " | ".join(columns) + " | paper, 4 tokens (RTX 4090) |",
             "|---|" + "---:|" * (len(columns) + 1)]
    for key, name in names.items():
        paper = f"~{PAPER_MS[key]:.0f}" if key in PAPER_MS else "—"
        lines.append(f"| {name} | " + " | ".join(f"{c[key]:.1f}" for c in columns.values()) + f" | {paper} |")
    rows = [{"case": label, **{k: round(v, 3) for k, v in c.items()}} for label, c in columns.items()]
    return "\n".join(lines), rows


def load_test(url: str, image: bytes, text: str, clients: int, requests: int) -> tuple[str, dict, bool]:
    def one_client(index: int) -> list[tuple[int, float]]:
        results = []
        with GenerationClient(url, timeout_s=600.0) as client:
            for _ in range(requests):
                start = time.perf_counter()
                try:
                    client.generate(image, text, max_tokens=4, retarget=True)
                    status = 200
                except GenerationServerError as error:
                    status = error.status or 0
                results.append((status, (time.perf_counter() - start) * 1000.0))
        return results

    start = time.perf_counter()
    with ThreadPoolExecutor(clients) as pool:
        answers = [r for rs in pool.map(one_client, range(clients)) for r in rs]
    wall_s = time.perf_counter() - start
    sent = clients * requests
    ok = [ms for status, ms in answers if status == 200]
    limited = sum(status == 429 for status, _ in answers)
    failed = len(answers) - len(ok) - limited
    lost = sent - len(answers)
    p50, p90, p99 = (float(np.percentile(ok, q)) for q in (50, 90, 99)) if ok else (float("nan"),) * 3
    stats = {"clients": clients, "requests": sent, "ok": len(ok), "429": limited, "failed": failed, "lost": lost,
             "p50_ms": p50, "p90_ms": p90, "p99_ms": p99, "max_ms": max(ok, default=float("nan")),
             "throughput_rps": len(ok) / wall_s}
    table = "\n".join([
        "| clients x requests | answered 200 | 429 | failed | lost | p50 ms | p90 ms | p99 ms | max ms | requests/s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        f"| {clients} x {requests} | {len(ok)} | {limited} | {failed} | {lost} | {p50:.0f} | {p90:.0f} | {p99:.0f} "
        f"| {stats['max_ms']:.0f} | {stats['throughput_rps']:.2f} |"])
    return table, stats, failed == 0 and lost == 0 and len(answers) == sent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--generator", default="checkpoints/generator_tiny_cpu")
    parser.add_argument("--dataset", help="take the image and instruction from this built dataset's test split")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--requests", type=int, default=4, help="requests per client in the load test")
    parser.add_argument("--quick", action="store_true", help="1 repeat, 2 clients x 2 requests")
    parser.add_argument("--csv", help="also write the numbers to this CSV file")
    args = parser.parse_args(argv)
    if args.quick:
        args.repeats, args.clients, args.requests = 1, 2, 2
    image, text = sample_frame(args.dataset)
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "server.log"
        process = start_server(args.generator, port, log)
        try:
            with GenerationClient(url, timeout_s=600.0) as client:
                health = wait_healthy(client, process, log)
                table, rows = latency_table(client, image, text, args.repeats)
            load, stats, complete = load_test(url, image, text, args.clients, args.requests)
        finally:
            process.terminate()
            process.wait(30)
    print(f"## Generation server latency: {health['model']} over HTTP on localhost\n")
    print(f"machine: {machine()}; server: 1 torch thread, one generation at a time, rate limit off")
    print(f"request: {len(image) / 1024:.1f} kB PNG, \"{text}\", greedy, retarget=true\n")
    print(table)
    print("\n### Load test (4 tokens + retargeting per request)\n")
    print(load)
    if args.csv:
        with open(args.csv, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=sorted({k for r in [*rows, stats] for k in r}))
            writer.writeheader()
            writer.writerows([*rows, {"case": "load", **stats}])
    if not complete:
        print(f"\nFAILED: {stats['failed']} failed and {stats['lost']} lost of {stats['requests']} requests")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
