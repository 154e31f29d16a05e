"""The seek-and-sample acceptance figures from an evaluation's runs (figures.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from console.scenarios.seek_sample.figures import (
    cascade_figure,
    paired_tests,
    storm_cascades,
    undecided_acceptance,
    undecided_profile,
)


def _run(alloc: str, seed: int, frac: float, t0: float | None, und: list[int],
         storm: bool = True) -> dict:
    mig = [{"trigger": "storm", "t_signal": 100.0, "outcome": "arrived", "arrived": 3,
            "connected_throughout": True, "duration_s": 50.0, "agent": "abe",
            "attention": [[100.0 + 2 * k, 1.0 + k, 1.0 + k / 2, 1.0] for k in range(4)],
            "z_migrate": [[100.0 + 2 * k, k, k / 2, 0.0] for k in range(4)]}] if storm else []
    return {"study": f"allocation_{alloc}", "seed": seed, "unsampled_fraction": frac,
            "first_detection_t": t0, "undecided_history": [[10.0 * k, u]
                                                           for k, u in enumerate(und)],
            "migrations": mig}


def _results() -> dict:
    return {"runs": [_run("cbpa", 0, 0.5, 10.0, [3, 1, 0, 2]),
                     _run("cbpa", 1, 0.6, 20.0, [3, 3, 1, 0], storm=False),
                     _run("cbpa", 2, 0.4, None, [1, 1, 1, 1]),
                     _run("kemna", 0, 0.7, 10.0, [0, 0, 0, 0]),
                     _run("kemna", 1, 0.8, 20.0, [0, 0, 0, 0]),
                     _run("kemna", 2, 0.4, None, [0, 0, 0, 0])]}


def test_paired_tests_pair_by_seed() -> None:
    p = paired_tests(_results())
    assert p["seeds"] == 3 and p["cbpa_lower"] == 2 and p["ties"] == 1
    assert p["diff_mean"] == pytest.approx((-0.2 - 0.2 + 0.0) / 3)
    assert 0.0 < p["t_p_cbpa_lower"] < p["t_p_two_sided"] <= 1.0


def test_undecided_profile_starts_at_each_runs_first_detection() -> None:
    ts, mean = undecided_profile(_results())
    # seed 0 from t = 10 s: 1, 0, 2; seed 1 from t = 20 s: 1, 0; seed 2 never detected
    np.testing.assert_array_equal(ts, [0.0, 10.0, 20.0])
    np.testing.assert_allclose(mean, [1.0, 0.0, 2.0])


def test_the_undecided_point_reads_an_eighth_of_the_fleet() -> None:
    """"Fewer than 1 in 8 boats" is a share of the fleet: with 8 boats a mean below 1
    boat at every point holds, and 1 boat at one point does not."""
    res = _results()
    for r in res["runs"]:
        r["switches"] = {f"b{i}": 1 for i in range(8)}
    u = undecided_acceptance(res)
    # the profile is 1, 0, 2 boats (above): its 2 at +20 s is a quarter of 8
    assert u["fleet"] == 8 and u["worst"] == 2.0 and u["worst_t"] == 20.0
    assert u["worst_share"] == 0.25 and u["points_at_or_above"] == 2 and not u["holds"]
    for r in res["runs"]:
        if r["study"] == "allocation_cbpa":
            r["undecided_history"] = [[t, min(u_, 1) if r["seed"] else 0]
                                      for t, u_ in r["undecided_history"]]
    u = undecided_acceptance(res)  # seed 0 never undecided, seed 1 at most 1 boat
    assert u["worst"] == 0.5 and u["worst_share"] == 0.0625 and u["holds"]
    res["runs"][0]["switches"] = {"a": 1}
    with pytest.raises(ValueError, match="fleet size"):
        undecided_acceptance(res)


def test_storm_cascades_and_the_figure(tmp_path: Path) -> None:
    cas = storm_cascades(_results())
    assert [c["seed"] for c in cas] == [0, 2] and cas[0]["outcome"] == "arrived"
    png = tmp_path / "cascade.png"
    assert cascade_figure(_results(), png) == 0
    assert png.stat().st_size > 1000
    with pytest.raises(ValueError, match="no storm migration"):
        cascade_figure({"runs": [_run("cbpa", 1, 0.5, 1.0, [0], storm=False)]}, png)
