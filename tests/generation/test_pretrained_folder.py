"""Model folders (config.json + model.safetensors): written whole, readable by others like any saved file."""

from __future__ import annotations

import os

import pytest
import torch

from generation.pretrained_io import atomic_folder, write_folder


def test_saved_folders_get_the_umask_permissions_not_private_ones(tmp_path):
    mask = os.umask(0o022)
    try:
        folder = write_folder(tmp_path / "model", {"format": "test"}, {"w": torch.ones(2)})
    finally:
        os.umask(mask)
    # mkdtemp makes 0700 folders and safetensors writes 0600 files: a model saved for a team was unreadable.
    assert folder.stat().st_mode & 0o777 == 0o755
    for name in ("config.json", "model.safetensors"):
        assert (folder / name).stat().st_mode & 0o777 == 0o644, name


def test_a_failed_folder_write_keeps_the_old_folder(tmp_path):
    folder = write_folder(tmp_path / "model", {"format": "old"}, {"w": torch.ones(2)})
    with pytest.raises(RuntimeError), atomic_folder(folder) as tmp:
        (tmp / "config.json").write_text("{}")
        raise RuntimeError("interrupted")
    assert '"old"' in (folder / "config.json").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model"]
