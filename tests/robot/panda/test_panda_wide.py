"""The built-in wide-region Panda task: it loads, its region is the stated rule, its starts are where it says."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from robot.errors import TaskError  # noqa: E402
from robot.panda.feasibility import feasibility_margin  # noqa: E402
from robot.panda.layouts import WIDE, region_boxes  # noqa: E402
from robot.panda.rollout import world_for  # noqa: E402
from robot.panda.starts import RegionStartSampler  # noqa: E402
from robot.panda.task_space import CupFeatures  # noqa: E402
from robot.panda.teachable import TEACHABLE_FRACTION, check_teachable, teachability  # noqa: E402
from robot.tasks import load_task  # noqa: E402
from robot.tasks.loader import builtin_task_names  # noqa: E402

#: The part of the region the initial demonstrations start from (the task file's comment).
INITIAL_PART = (np.array([0.26, -0.15, 0.36, -0.25]), np.array([0.36, 0.15, 0.52, 1.36]))


@pytest.fixture(scope="module")
def wide():
    return load_task("panda_wide")


@pytest.fixture(scope="module")
def features(panda, wide):
    return CupFeatures(panda, wide.cup.placement)


def test_panda_wide_is_a_built_in_task_with_its_obstacles(wide):
    assert "panda_wide" in builtin_task_names()
    assert wide.name == "panda_wide" and wide.policy_space == "task" and wide.starts.shape == (11, 7)
    assert {o.name for o in wide.obstacles} == {"table", "pedestal", "post", "wall_segment", "shelf"}
    assert wide.box.open_sides == ("-x",)  # the right side closed: its band must go round the box


def test_the_region_bounds_are_the_wide_rule(wide):
    """The file's region of interest is robot.panda.layouts.region_boxes with the WIDE rule, to 0.1 mm:
    growing or moving any bound (e.g. the upper bounds by 5 cm) fails here."""
    expected = region_boxes(wide.box, wide.cup, WIDE)
    region = wide.region_of_interest
    assert region.n_boxes == len(expected)
    np.testing.assert_allclose(region.low, [b["low"] for b in expected], rtol=0, atol=1e-4)
    np.testing.assert_allclose(region.high, [b["high"] for b in expected], rtol=0, atol=1e-4)
    # wide: a band in front and one to the right, four 10 cm layers of heights, 2.7 rad of headings
    assert region.n_boxes == 2 and WIDE.sides == ("-x", "-y")
    assert np.all(region.high[:, 2] - region.low[:, 2] >= 0.4)
    assert np.all(region.high[:, 3] - region.low[:, 3] >= 2.6)


def test_initial_starts_cover_one_part_of_the_region(wide, features):
    """The cup poses of the initial starts lie in the stated part (in front of the front face), inside the region."""
    phi = features(wide.starts)
    lo, hi = INITIAL_PART
    assert np.all((phi >= lo - 5e-3) & (phi <= hi + 5e-3)), np.round(phi, 3)
    assert wide.region_of_interest.contains(phi, tol=1e-3).all()
    # one part only: the part is a small share of the region's volume
    share = np.prod(hi - lo) / wide.region_of_interest.volumes.sum()
    assert share < 0.05


def test_region_draws_lie_in_the_stated_bounds_and_spread_over_them(wide, features):
    """The region starts' cup poses (the random strategy's and held-out starts) are in the file's bounds, and
    they are not confined to the initial part: the draws reach both boxes."""
    world = world_for(wide)
    sampler = RegionStartSampler(wide, lambda q: feasibility_margin(wide, world, q), features)
    Q = sampler.draws(np.random.default_rng(5), 12)
    phi = features(Q)
    region = wide.region_of_interest
    inside = (phi[:, None, :] >= region.low[None] - 1e-3) & (phi[:, None, :] <= region.high[None] + 1e-3)
    which = inside.all(axis=2)
    assert which.any(axis=1).all()
    assert which.any(axis=0).all()  # both the front and the right band
    lo, hi = INITIAL_PART
    assert not np.all((phi >= lo) & (phi <= hi), axis=1).all()


@pytest.mark.slow
def test_panda_wide_is_teachable(wide):
    """The teacher succeeds from at least TEACHABLE_FRACTION of the region's draws (8 draws; 4 in the default run)."""
    draws = 8 if os.environ.get("ACTIVE_BGMM_FULL") == "1" else 4
    r = teachability(wide, draws=draws)
    assert r.draws == draws and r.fraction >= TEACHABLE_FRACTION, r


def test_an_unteachable_requirement_names_the_fractions(wide):
    """check_teachable raises a TaskError naming the measured and the required fraction."""
    with pytest.raises(TaskError, match=r"not teachable: the teacher succeeded from \d of 2 region draws "
                                        r"\(\d\.\d\d < the required 1\.01"):
        check_teachable(wide, fraction=1.01, draws=2)
