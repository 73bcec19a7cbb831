"""Batch retargeting: every human motion of a folder to one G1 clip each, with a quality report.

Run: ``python -m generation.retarget.cli INPUT_DIR OUTPUT_DIR [--format auto|smpl|amass|humanml3d]``

Inputs (readers from :mod:`generation.smpl.formats`, imported when needed):

- ``smpl``: ``*.npz`` files written by ``save_smpl_motion`` (format "zerowbc-smpl"), found recursively;
- ``amass``: AMASS ``*.npz`` files (SMPL+H / SMPL-X), found recursively;
- ``humanml3d``: a HumanML3D root (``new_joints/<id>.npy`` with ``texts/<id>.txt``), one clip per id;
- ``auto`` (default): a HumanML3D root when ``INPUT_DIR/new_joints`` exists, otherwise every ``*.npz``
  read by ``load_smpl`` (which tells ZeroWBC, AMASS and Nymeria files apart by their fields).

Outputs: ``OUTPUT_DIR/<input path relative to INPUT_DIR, .npz>`` per motion, written atomically
(:meth:`MotionClip.save`), and ``retarget_report.md`` / ``retarget_report.json``: the quality report
of :mod:`generation.retarget.report`, per-clip numbers, and every skipped input with the reason.
An input that cannot be read or retargeted is skipped, never aborts the batch; the exit status is
1 when any input was skipped (2 when none could be retargeted), 0 otherwise.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from generation.retarget.ik import Retargeter
from generation.retarget.mapping import RetargetConfig
from generation.retarget.report import format_markdown, quality_report
from zerowbc_envs.utils.atomic import atomic_write_text

logger = logging.getLogger(__name__)

FORMATS: tuple[str, ...] = ("auto", "smpl", "amass", "humanml3d")
REPORT_STEM = "retarget_report"
# Per-clip numbers copied into the JSON report.
_CLIP_FIELDS = ("input", "frames", "frames_per_second", "ee_error_mean", "ee_error_max", "skate_max",
                "penetration_max", "joint_limit_violations", "repaired_frames", "human_height")


@dataclass(frozen=True)
class InputItem:
    """One motion to retarget: a display name, the output path, and how to load it."""

    name: str
    output: Path
    load: Callable[[], Any]


def _npz_items(input_dir: Path, output_dir: Path, loader: Callable[[Path], Any]) -> list[InputItem]:
    items = []
    output = output_dir.resolve()
    for path in sorted(input_dir.rglob("*.npz")):
        if path.name.startswith(".") or path.resolve().is_relative_to(output):
            continue  # temporary files, and our own outputs when OUTPUT_DIR is inside INPUT_DIR
        relative = path.relative_to(input_dir)
        items.append(InputItem(str(relative), output_dir / relative.with_suffix(".npz"),
                               lambda path=path: loader(path)))
    return items


def _humanml3d_items(input_dir: Path, output_dir: Path) -> list[InputItem]:
    from generation.smpl.formats import load_humanml3d

    ids = sorted(p.stem for p in (input_dir / "new_joints").glob("*.npy"))
    return [InputItem(f"new_joints/{i}.npy", output_dir / f"{i}.npz",
                      lambda i=i: load_humanml3d(input_dir, i)) for i in ids]


def discover(input_dir: Path, output_dir: Path, fmt: str = "auto") -> list[InputItem]:
    """The motions of ``input_dir`` in format ``fmt`` (see the module docstring), in name order."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; expected one of {list(FORMATS)}")
    if not input_dir.is_dir():
        raise FileNotFoundError(f"input folder not found: {input_dir}")
    if fmt == "humanml3d" or (fmt == "auto" and (input_dir / "new_joints").is_dir()):
        return _humanml3d_items(input_dir, output_dir)
    from generation.smpl import formats

    loader = {"smpl": formats.load_smpl_motion, "amass": formats.load_amass, "auto": formats.load_smpl}[fmt]
    return _npz_items(input_dir, output_dir, loader)


@dataclass
class BatchSummary:
    """What a batch did: written clips (input name -> output path), skipped inputs (-> reason), the quality."""

    written: dict[str, Path]
    skipped: dict[str, str]
    existing: list[str]
    quality: dict[str, Any]
    clips: dict[str, dict[str, Any]]


def retarget_folder(input_dir: str | os.PathLike, output_dir: str | os.PathLike, fmt: str = "auto",
                    config: RetargetConfig | None = None, skip_existing: bool = False,
                    progress: bool = True) -> BatchSummary:
    """Retarget every motion of ``input_dir`` into ``output_dir`` and write the reports there."""
    input_dir, output_dir = Path(input_dir), Path(output_dir)
    items = discover(input_dir, output_dir, fmt)
    retargeter = Retargeter(config)
    written: dict[str, Path] = {}
    skipped: dict[str, str] = {}
    existing: list[str] = []
    reports = []
    clips: dict[str, dict[str, Any]] = {}
    bar = tqdm(items, desc="retarget", unit="motion", disable=not progress)
    for item in bar:
        bar.set_postfix_str(item.name[-40:], refresh=False)
        if skip_existing and item.output.exists():
            existing.append(item.name)
            continue
        try:
            motion = item.load()
            result = retargeter.retarget(motion)
            clip = replace(result.clip, name=item.output.stem)
            clip.save(item.output)
        except Exception as error:  # noqa: BLE001  (a bad input is reported, the batch goes on)
            skipped[item.name] = f"{type(error).__name__}: {error}"
            logger.warning("skipped %s: %s", item.name, skipped[item.name])
            continue
        written[item.name] = item.output
        reports.append(result.report)
        clips[item.name] = {key: result.report[key] for key in _CLIP_FIELDS}
    quality = quality_report(reports)
    summary = BatchSummary(written, skipped, existing, quality, clips)
    write_reports(output_dir, summary, input_dir, fmt)
    return summary


def write_reports(output_dir: Path, summary: BatchSummary, input_dir: Path, fmt: str) -> tuple[Path, Path]:
    """``retarget_report.md`` and ``retarget_report.json`` in ``output_dir``."""
    markdown = format_markdown(summary.quality, title=f"Retargeting quality: {input_dir}", failures=summary.skipped)
    payload = {
        "input_dir": str(input_dir), "output_dir": str(output_dir), "format": fmt,
        "written": len(summary.written), "skipped": summary.skipped, "already_existing": summary.existing,
        "quality": summary.quality, "clips": summary.clips,
    }
    md_path, json_path = output_dir / f"{REPORT_STEM}.md", output_dir / f"{REPORT_STEM}.json"
    atomic_write_text(md_path, markdown)
    atomic_write_text(json_path, json.dumps(payload, indent=2, sort_keys=True, default=str))
    return md_path, json_path


def _summary_lines(summary: BatchSummary, output_dir: Path) -> Iterator[str]:
    quality = summary.quality
    yield f"retargeted {len(summary.written)} motions into {output_dir}"
    if summary.existing:
        yield f"kept {len(summary.existing)} existing outputs"
    if quality.get("clips"):
        yield (f"  {quality['frames']} frames at {quality['frames_per_second']:.0f} frames/s; end-effector error "
               f"mean {100 * quality['ee_error_mean']:.2f} cm, foot skate max {100 * quality['skate_max']:.2f} cm, "
               f"penetration max {100 * quality['penetration_max']:.2f} cm")
    if summary.skipped:
        yield f"skipped {len(summary.skipped)} inputs:"
        for name, reason in summary.skipped.items():
            yield f"  {name}: {reason}"
    yield f"report: {output_dir / (REPORT_STEM + '.md')}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m generation.retarget.cli", description=__doc__.splitlines()[0])
    parser.add_argument("input_dir", type=Path, help="folder of human motions")
    parser.add_argument("output_dir", type=Path, help="folder for the G1 clips and the report")
    parser.add_argument("--format", choices=FORMATS, default="auto", help="input format (default: auto)")
    parser.add_argument("--fps", type=float, default=RetargetConfig.fps, help="output frame rate (default: 50)")
    parser.add_argument("--skip-existing", action="store_true", help="keep outputs that already exist")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        summary = retarget_folder(args.input_dir, args.output_dir, args.format, RetargetConfig(fps=args.fps),
                                  skip_existing=args.skip_existing, progress=not args.no_progress)
    except (FileNotFoundError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for line in _summary_lines(summary, args.output_dir):
        print(line)
    if summary.skipped:
        return 2 if not summary.written and not summary.existing else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
