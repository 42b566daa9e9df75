"""Raw synthetic roots in the Ego-Exo4D / HOT3D layouts and a dataset built from them (shared, built once)."""

from __future__ import annotations

import shutil
from dataclasses import replace

import pytest

SMALL = dict(width=128, height=128, actions=2, spacing_s=4.5, supersample=1)
#: the build every test compares against: the synthetic HOT3D clip moves its object less than the paper's 10 cm
READERS = {"hot3d": {"min_displacement_m": 0.0}, "egoexo4d": {"pinhole_focal": 900.0}}
#: at 128² the shape-pixels test rightly drops the one validation clip (a container 72° off, not marked symmetric),
#: which would leave that split empty; these builds test the machinery (``test_curate.py`` tests the rule)
OVERRIDES = {"curate": {"max_pose_disagreement_deg": None}}


def build_config(**kw):
    from egotraj_builders.build import BuildConfig

    return BuildConfig(**{"shard_maxcount": 2, "readers": READERS, "plots": False, "overrides": OVERRIDES, **kw})


def release_copy(raw, layout: str, tmp_path_factory):
    """A copy of ``raw/<layout>`` as the release has it: without the ground_truth/ sidecar."""
    root = tmp_path_factory.mktemp("real") / layout
    shutil.copytree(raw / layout, root, ignore=shutil.ignore_patterns("ground_truth"))
    return root


@pytest.fixture(scope="session")
def raw(tmp_path_factory):
    pytest.importorskip("open3d", reason="install egotraj[build]")
    from egotraj_builders.synthetic.egoexo4d_layout import write_egoexo4d
    from egotraj_builders.synthetic.hot3d_layout import write_hot3d
    from egotraj_builders.synthetic.world import TakeConfig

    root = tmp_path_factory.mktemp("raw")
    cfg = TakeConfig(**SMALL)
    write_egoexo4d(root / "ee", 3, seed=3, config=cfg, progress=False)
    write_hot3d(root / "h", 1, seed=3, config=replace(cfg, actions=1), progress=False)
    return root


@pytest.fixture(scope="session")
def dataset(raw, tmp_path_factory):
    from egotraj_builders.build import build

    out = tmp_path_factory.mktemp("ds") / "egotraj"
    summary = build(out, egoexo4d=raw / "ee", hot3d=raw / "h", cfg=build_config(plots=True))
    return out, summary
