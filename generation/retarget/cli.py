"""Batch retargeting: every human motion of a folder to one G1 clip each, with a quality report.

Run: ``python -m generation.retarget.cli INPUT_DIR OUTPUT_DIR [--format auto|smpl|amass|humanml3d|joints]``

Inputs (readers from :mod:`generation.smpl.formats` and :mod:`generation.smpl.joint_positions`, imported
when needed), found recursively:

- ``smpl``: ``*.npz`` files written by ``save_smpl_motion`` (format "zerowbc-smpl");
- ``amass``: AMASS ``*.npz`` files (SMPL+H / SMPL-X);
- ``humanml3d``: a HumanML3D root (``new_joints/<id>.npy`` with ``texts/<id>.txt``), one clip per id;
- ``joints``: named joint positions (``load_joint_positions``): every ``*.npz`` (``positions``,
  ``joint_names``, ...), ``*.npy`` (with a sidecar ``<stem>.json``) and ``*.csv`` (``<joint>_x,_y,_z``
  columns); ``--input-fps``, ``--up-axis`` and ``--units`` fill what a file does not say (a file that says
  otherwise is an error), ``--name-map`` (a JSON file or a built-in skeleton) replaces skeleton detection;
- ``auto`` (default): a HumanML3D root when ``INPUT_DIR/new_joints`` exists; otherwise each ``*.npz`` with
  ``positions`` and ``joint_names`` fields, ``*.npy`` with a sidecar ``.json`` and ``*.csv`` with joint
  columns is read as joint positions, and every other ``*.npz`` by ``load_smpl`` (which tells ZeroWBC,
  AMASS and Nymeria files apart by their fields).

Outputs: ``OUTPUT_DIR/<input path relative to INPUT_DIR, .npz>`` per motion, written atomically
(:meth:`MotionClip.save`), and ``retarget_report.md`` / ``retarget_report.json``: the quality report
of :mod:`generation.retarget.report`, per-clip numbers, and every skipped input with the reason.
An input that cannot be read or retargeted is skipped, never aborts the batch (nor does a second input
with the same output path, e.g. ``a.csv`` beside ``a.npz``: it is skipped). Exit status: 0 when every
input was retargeted, 1 when some were skipped, 2 when none could be; 2 with a one-line message, before
any work, for bad arguments, an ``OUTPUT_DIR`` equal to ``INPUT_DIR``, or a folder without inputs.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from generation.retarget.ik import Retargeter
from generation.retarget.mapping import RetargetConfig
from generation.retarget.report import format_markdown, quality_report
from zerowbc_envs.utils.atomic import atomic_write_text

logger = logging.getLogger(__name__)

FORMATS: tuple[str, ...] = ("auto", "smpl", "amass", "humanml3d", "joints")
# What each format reads, for the message about a folder without inputs.
ACCEPTS: dict[str, str] = {
    "smpl": "*.npz written by save_smpl_motion", "amass": "AMASS *.npz",
    "humanml3d": "a HumanML3D root with new_joints/<id>.npy",
    "joints": "*.npz with positions and joint_names, *.npy with a sidecar <stem>.json, *.csv with <joint>_x,_y,_z "
              "columns",
}
ACCEPTS["auto"] = f"{ACCEPTS['humanml3d']}; SMPL/AMASS/Nymeria *.npz; {ACCEPTS['joints']}"
JOINT_SUFFIXES: tuple[str, ...] = (".npz", ".npy", ".csv")
REPORT_STEM = "retarget_report"
# Per-clip numbers copied into the JSON report.
_CLIP_FIELDS = ("input", "frames", "frames_per_second", "ee_error_mean", "ee_error_max", "skate_max",
                "penetration_max", "joint_limit_violations", "repaired_frames", "human_height", "jitter",
                "limit_time_max", "floating_share", "suspect")


@dataclass(frozen=True)
class InputItem:
    """One motion to retarget: a display name, the output path, and how to load it (or why it is skipped)."""

    name: str
    output: Path
    load: Callable[[], Any]
    problem: str = ""


class NoInputsError(ValueError):
    """A folder holds nothing the chosen format reads."""


def _files(input_dir: Path, output_dir: Path) -> list[Path]:
    """Every file below ``input_dir`` in name order, without temporary files and, when ``output_dir`` lies
    inside ``input_dir``, our own outputs."""
    root, output = input_dir.resolve(), output_dir.resolve()
    inside = output != root and output.is_relative_to(root)
    return sorted(path for path in input_dir.rglob("*") if path.is_file() and not path.name.startswith(".")
                  and not (inside and path.resolve().is_relative_to(output)))


def _file_items(input_dir: Path, output_dir: Path, fmt: str, joint_options: Mapping[str, Any]) -> list[InputItem]:
    from generation.smpl import formats, joint_positions

    def read_joints(path: Path) -> Any:
        return joint_positions.load_joint_positions(path, **joint_options)

    smpl_loader = {"smpl": formats.load_smpl_motion, "amass": formats.load_amass}.get(fmt, formats.load_smpl)
    files = _files(input_dir, output_dir)
    items, owners = [], {path.resolve(): f"the input {path.relative_to(input_dir)}" for path in files}
    for path in files:
        suffix = path.suffix.lower()
        if fmt == "joints" and suffix in JOINT_SUFFIXES:
            loader = read_joints
        elif fmt == "auto" and suffix in JOINT_SUFFIXES and joint_positions.is_joint_positions_file(path):
            loader = read_joints
        elif fmt != "joints" and suffix == ".npz":
            loader = smpl_loader
        else:
            continue
        relative = path.relative_to(input_dir)
        output = output_dir / relative.with_suffix(".npz")
        owner = owners.setdefault(output.resolve(), f"the output of {relative}")
        # a.csv beside a.npz: the first in name order keeps the output, the other is skipped.
        problem = "" if owner == f"the output of {relative}" else f"its output {output} would be {owner}; rename one"
        items.append(InputItem(str(relative), output, lambda path=path, loader=loader: loader(path), problem))
    return items


def _humanml3d_items(input_dir: Path, output_dir: Path) -> list[InputItem]:
    from generation.smpl.formats import load_humanml3d

    ids = sorted(p.stem for p in (input_dir / "new_joints").glob("*.npy"))
    return [InputItem(f"new_joints/{i}.npy", output_dir / f"{i}.npz",
                      lambda i=i: load_humanml3d(input_dir, i)) for i in ids]


def _found(input_dir: Path, output_dir: Path) -> str:
    counts = Counter(path.suffix.lower() or "(no suffix)" for path in _files(input_dir, output_dir))
    return ", ".join(f"{n} {suffix}" for suffix, n in sorted(counts.items())) or "no files"


def discover(input_dir: Path, output_dir: Path, fmt: str = "auto",
             joint_options: Mapping[str, Any] | None = None) -> list[InputItem]:
    """The motions of ``input_dir`` in format ``fmt`` (see the module docstring), in name order.

    ``joint_options``: keyword arguments of :func:`~generation.smpl.joint_positions.load_joint_positions`
    (``fps``, ``name_map``, ``up_axis``, ``units``) for joint-position inputs. Raises :class:`NoInputsError`
    when there is nothing to read, and ``ValueError`` when ``output_dir`` is ``input_dir``.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; expected one of {list(FORMATS)}")
    if not input_dir.is_dir():
        raise FileNotFoundError(f"input folder not found: {input_dir}")
    if output_dir.resolve() == input_dir.resolve():
        raise ValueError(f"the output folder {output_dir} is the input folder; choose another one")
    if fmt == "humanml3d" or (fmt == "auto" and (input_dir / "new_joints").is_dir()):
        items = _humanml3d_items(input_dir, output_dir)
    else:
        items = _file_items(input_dir, output_dir, fmt, joint_options or {})
    if not items:
        raise NoInputsError(f"no {fmt} motion inputs in {input_dir} (found {_found(input_dir, output_dir)}); "
                            f"--format {fmt} reads {ACCEPTS[fmt]}")
    return items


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
                    progress: bool = True, joint_options: Mapping[str, Any] | None = None) -> BatchSummary:
    """Retarget every motion of ``input_dir`` into ``output_dir`` and write the reports there
    (``joint_options``: see :func:`discover`)."""
    input_dir, output_dir = Path(input_dir), Path(output_dir)
    items = discover(input_dir, output_dir, fmt, joint_options)
    retargeter = Retargeter(config)
    written: dict[str, Path] = {}
    skipped: dict[str, str] = {}
    existing: list[str] = []
    reports = []
    clips: dict[str, dict[str, Any]] = {}
    bar = tqdm(items, desc="retarget", unit="motion", disable=not progress)
    for item in bar:
        bar.set_postfix_str(item.name[-40:], refresh=False)
        if item.problem:
            skipped[item.name] = item.problem
            logger.warning("skipped %s: %s", item.name, item.problem)
            continue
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


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line and exit status 2 from main, not usage + SystemExit
        raise _UsageError(message)


def _input_fps(text: str) -> float:
    from generation.smpl.joint_positions import FPS_RANGE

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not FPS_RANGE[0] <= value <= FPS_RANGE[1]:
        raise argparse.ArgumentTypeError(f"{value:g} is outside {FPS_RANGE[0]:g}-{FPS_RANGE[1]:g} Hz")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m generation.retarget.cli", description=__doc__.splitlines()[0])
    parser.add_argument("input_dir", type=Path, help="folder of human motions")
    parser.add_argument("output_dir", type=Path, help="folder for the G1 clips and the report (not INPUT_DIR)")
    parser.add_argument("--format", choices=FORMATS, default="auto", help="input format (default: auto)")
    parser.add_argument("--fps", type=float, default=RetargetConfig.fps, help="output frame rate (default: 50)")
    joints = parser.add_argument_group("joint-position inputs", "used where a file does not say; a file that "
                                       "says otherwise is an error")
    joints.add_argument("--input-fps", type=_input_fps, help="their frame rate (1-1000 Hz)")
    joints.add_argument("--up-axis", choices=("y", "z"), help="their up axis (y: right-handed, +z forward)")
    joints.add_argument("--units", choices=("m", "cm", "mm"), help="their length unit")
    joints.add_argument("--name-map", metavar="FILE", help="JSON map {smpl_joint: name or {name: weight}}, or a "
                        "built-in skeleton (smpl22, smplh52, mixamo, xsens_mvn); default: detected from the names")
    parser.add_argument("--skip-existing", action="store_true", help="keep outputs that already exist")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except _UsageError as error:
        print(f"error: {error} (see --help)", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        joint_options: dict[str, Any] = {"fps": args.input_fps, "up_axis": args.up_axis, "units": args.units}
        if args.name_map is not None:
            from generation.smpl.name_maps import SKELETONS, load_name_map

            loaded = load_name_map(args.name_map)  # once: a bad map fails before any work
            joint_options["name_map"] = args.name_map if args.name_map in SKELETONS else loaded
        summary = retarget_folder(args.input_dir, args.output_dir, args.format, RetargetConfig(fps=args.fps),
                                  skip_existing=args.skip_existing, progress=not args.no_progress,
                                  joint_options=joint_options)
    except (OSError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for line in _summary_lines(summary, args.output_dir):
        print(line)
    if summary.skipped:
        return 2 if not summary.written and not summary.existing else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
