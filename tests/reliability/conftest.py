"""Small raw roots and a clip directory for the fault-injection tests (built once per session)."""

from __future__ import annotations

import shutil

import pytest


@pytest.fixture(scope="session")
def tiny_raw(tmp_path_factory):
    """One Ego-Exo4D take (two actions) and one HOT3D clip at 96², in the real layouts, with the sidecar."""
    pytest.importorskip("open3d", reason="install egotraj[build]")
    from dataclasses import replace

    from egotraj_builders.synthetic.egoexo4d_layout import write_egoexo4d
    from egotraj_builders.synthetic.hot3d_layout import write_hot3d
    from egotraj_builders.synthetic.world import TakeConfig

    root = tmp_path_factory.mktemp("tiny_raw")
    cfg = TakeConfig(width=96, height=96, actions=2, spacing_s=4.5, supersample=1)
    write_egoexo4d(root / "ee", 1, seed=11, config=cfg, progress=False)
    write_hot3d(root / "h", 1, seed=11, config=replace(cfg, actions=1), progress=False)
    return root


@pytest.fixture
def raw_copy(tiny_raw, tmp_path):
    """A private copy to edit."""
    dst = tmp_path / "raw"
    shutil.copytree(tiny_raw, dst)
    return dst


@pytest.fixture(scope="session")
def clip_dir(tmp_path_factory):
    """A clip directory (the `egotraj extract` contract) at 96²."""
    pytest.importorskip("open3d", reason="install egotraj[build]")
    from egotraj_builders.synthetic.clip_layout import write_clip
    from egotraj_builders.synthetic.world import TakeConfig

    d = tmp_path_factory.mktemp("clip") / "c"
    write_clip(d, seed=2, config=TakeConfig(width=96, height=96, supersample=1), progress=False)
    return d


BUILD_READERS = {"hot3d": {"min_displacement_m": 0.0}}
# at 96² the refinement against the first frame is refused at most steps, which curation rightly drops
# (min_pinned_share); the rebuild tests need a kept sample
BUILD_OVERRIDES = {"curate": {"min_pinned_share": None}}
