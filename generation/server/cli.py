"""``zerowbc serve``: run the generation server (FastAPI under uvicorn) until Ctrl-C.

    zerowbc serve --generator checkpoints/generator_tiny_cpu --host 127.0.0.1 --port 8000 [--rate 5 --burst 10]

The model is loaded and the port bound before the server starts, so a bad folder, a port out of
range or in use is one error line with exit status 2. ``--rate 0`` turns the per-client limit off.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import socket
import sys

from zerowbc_envs import cli as env_cli

logger = logging.getLogger(__name__)
DEFAULT_GENERATOR = "checkpoints/generator_tiny_cpu"


def _settings(args: argparse.Namespace):
    from generation.server.settings import ServerSettings

    try:
        return ServerSettings(generator=args.generator, max_image_bytes=args.max_image_bytes,
                              max_image_side=args.max_image_side, max_instruction_chars=args.max_instruction_chars,
                              max_tokens_cap=args.max_tokens, rate_per_s=args.rate, rate_burst=args.burst,
                              allow_retarget=not args.no_retarget, device=args.device)
    except (TypeError, ValueError) as error:
        raise env_cli.CLIError(str(error)) from error


def _bind(host: str, port: int) -> socket.socket:
    if not 1 <= port <= 65535:
        raise env_cli.CLIError(f"--port {port} is out of range; give a port from 1 to 65535")
    try:
        info = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
        sock = socket.socket(info[0], socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(info[4])
    except OSError as error:
        raise env_cli.CLIError(f"cannot listen on {host}:{port}: {error.strerror or error}") from error
    return sock


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from generation.server.app import create_app
    from generation.server.service import GenerationService

    settings = _settings(args)
    if args.torch_threads is not None:
        if args.torch_threads < 1:
            raise env_cli.CLIError(f"--torch-threads must be >= 1, got {args.torch_threads}")
        import torch

        torch.set_num_threads(args.torch_threads)
    sock = _bind(args.host, args.port)  # before the seconds of loading: a taken port fails at once
    logging.getLogger("generation").setLevel(logging.WARNING if args.quiet else logging.INFO)
    try:
        try:
            service = GenerationService(settings)
        except Exception as error:  # a user's folder: torch, safetensors and transformers errors vary
            detail = " ".join(f"{type(error).__name__}: {error}".split())  # HF messages span lines
            raise env_cli.CLIError(f"cannot load the generator {settings.generator}: {detail}") from error
        config = uvicorn.Config(create_app(settings, service), log_level="warning" if args.quiet else "info")
        logger.info("serving %s on http://%s:%d (rate limit %s)", settings.model_name, args.host, args.port,
                    f"{settings.rate_per_s:g}/s, burst {settings.rate_burst}" if settings.rate_limited else "off")
        uvicorn.Server(config).run(sockets=[sock])
    finally:
        sock.close()
    return 0


def add_parser(commands: argparse._SubParsersAction) -> None:
    from generation.server.settings import ServerSettings

    d = {f.name: f for f in dataclasses.fields(ServerSettings)}  # the defaults live in the settings only
    serve = commands.add_parser("serve", help="serve the motion generator over HTTP (POST /v1/generate)")
    serve.add_argument("--generator", default=DEFAULT_GENERATOR, help="generator folder (default: %(default)s)")
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default: %(default)s)")
    serve.add_argument("--port", type=int, default=8000, help="TCP port (default: %(default)s)")
    serve.add_argument("--rate", type=float, default=d["rate_per_s"].default,
                       help="requests a second per client host, 0 = no limit (default: %(default)s)")
    serve.add_argument("--burst", type=int, default=d["rate_burst"].default,
                       help="requests a client may send at once (default: %(default)s)")
    serve.add_argument("--max-tokens", dest="max_tokens", type=int, default=d["max_tokens_cap"].default,
                       help="largest max_tokens a request may ask (default: %(default)s)")
    serve.add_argument("--max-image-bytes", dest="max_image_bytes", type=int, default=d["max_image_bytes"].default,
                       help="largest image file accepted (default: %(default)s)")
    serve.add_argument("--max-image-side", dest="max_image_side", type=int, default=d["max_image_side"].default,
                       help="largest image width or height in pixels (default: %(default)s)")
    serve.add_argument("--max-instruction-chars", dest="max_instruction_chars", type=int,
                       default=d["max_instruction_chars"].default,
                       help="longest instruction accepted (default: %(default)s)")
    serve.add_argument("--no-retarget", dest="no_retarget", action="store_true",
                       help="refuse retarget=true (no G1 IK on this machine)")
    serve.add_argument("--device", default=d["device"].default, help="torch device (default: %(default)s)")
    serve.add_argument("--torch-threads", dest="torch_threads", type=int,
                       help="torch CPU threads (default: torch's; 1 suits the tiny CPU model)")
    serve.set_defaults(run=cmd_serve)


def main(argv: list[str] | None = None) -> int:
    from generation.cli_common import standalone_main

    return standalone_main("serve", add_parser, argv)


if __name__ == "__main__":
    sys.exit(main())
