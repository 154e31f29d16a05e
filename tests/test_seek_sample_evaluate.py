"""cbpa evaluate seek_sample: the jobs it runs and the figures the issue-9 acceptance is
read from (paired unsampled fraction, storm and operator migrations)."""

from __future__ import annotations

import argparse

from console.cli.evaluate import format_seek_sample, seek_sample_jobs, summarize_seek_sample


def _args(**kw: object) -> argparse.Namespace:
    base = {"seeds": 2, "duration": 1800.0, "storms": "on", "bloom_zones": "both",
            "migration_seeds": 1, "signal_at": 300.0, "migration_window": 600.0}
    return argparse.Namespace(**{**base, **kw})


def _alloc(alloc: str, seed: int, unsampled: float, storm_done: float | None) -> dict:
    blooms = [{"t0": 60.0, "t1": 960.0, "first_sample_after_s": 200.0, "sampled": 8},
              {"t0": 1000.0, "t1": 1900.0, "first_sample_after_s": None, "sampled": 0}]
    mig = [{"trigger": "storm", "t_signal": 1300.0, "t_done": storm_done,
            "duration_s": None if storm_done is None else storm_done - 1300.0,
            "connected_throughout": storm_done is not None}]
    return {"study": f"allocation_{alloc}", "seed": seed, "duration": 1800.0,
            "unsampled_fraction": unsampled, "unsampled_fraction_ended": unsampled / 2,
            "unsampled_fraction_occupied": unsampled, "first_sample_after_s_mean": 200.0,
            "mean_degree": 4.0, "switches_per_vehicle": 3.0, "samples_taken": 8,
            "samples_appeared": 16, "blooms": blooms, "migrations": mig}


def _mig(dyn: str, seed: int, arrived: bool) -> dict:
    return {"study": f"migration_dynamic_{dyn}", "seed": seed, "arrived": arrived,
            "duration_s": 190.0 if arrived else None, "connected_throughout": arrived,
            "connected_at_signal": True, "in_new_zone": 8 if arrived else 1}


def test_jobs_default_to_the_shipped_mission_and_pair_allocations_by_seed() -> None:
    jobs = seek_sample_jobs(_args())
    alloc = [j for j in jobs if j[0].startswith("allocation")]
    assert [(j[0], j[1]) for j in alloc] == [("allocation_cbpa", 0), ("allocation_kemna", 0),
                                             ("allocation_cbpa", 1), ("allocation_kemna", 1)]
    assert all(j[3] == {"allocation": j[0].split("_")[1]} and j[4] is None for j in alloc)
    mig = [j for j in jobs if j[0].startswith("migration")]
    assert [j[3]["dynamic_attention"] for j in mig] == ["true", "false"]
    assert all(j[3]["storms"] == "false" and j[4] == 300.0 and j[2] == 600.0 for j in mig)
    calm = seek_sample_jobs(_args(storms="off", bloom_zones="start", migration_seeds=0))
    assert all(j[3]["storms"] == "false" and j[3]["bloom_zones"] == "xray" for j in calm)
    assert len(calm) == 4


def test_set_reaches_every_run_and_a_studys_own_key_is_refused() -> None:
    """``--set`` overrides go into every run of both studies (they were silently dropped);
    a key a study sets itself (the allocation it compares, the storms of the migration
    study) would hold in some runs and not others, so it is refused."""
    import pytest

    from console.cli import CLIError

    jobs = seek_sample_jobs(_args(overrides=["couplings=tuned", "gamma=0.02"]))
    assert len(jobs) == 6
    assert all(j[3]["couplings"] == "tuned" and j[3]["gamma"] == "0.02" for j in jobs)
    assert {j[3]["allocation"] for j in jobs if j[0].startswith("allocation")} == {
        "cbpa", "kemna"}
    for key in ("allocation=kemna", "storms=false", "dynamic_attention=true"):
        with pytest.raises(CLIError, match=key.split("=")[0]):
            seek_sample_jobs(_args(overrides=[key]))
    with pytest.raises(CLIError, match="KEY=VALUE"):
        seek_sample_jobs(_args(overrides=["gamma"]))


def test_summary_pairs_by_seed_and_counts_migrations() -> None:
    results = [_alloc("cbpa", 0, 0.5, 1500.0), _alloc("kemna", 0, 0.75, None),
               _alloc("cbpa", 1, 0.75, 1500.0), _alloc("kemna", 1, 0.5, 1490.0),
               _alloc("cbpa", 2, 0.1, None),  # unpaired: left out of every figure
               _mig("true", 0, True), _mig("false", 0, False)]
    s = summarize_seek_sample(results)
    p = s["paired"]["unsampled_fraction"]
    assert p["seeds"] == 2 and p["cbpa_lower"] == 1 and p["cbpa_higher"] == 1
    assert p["diff"]["mean"] == 0.0 and p["ties"] == 0
    c = s["allocation"]["cbpa"]
    assert c["unsampled_fraction"]["n"] == 2 and c["unsampled_fraction"]["mean"] == 0.625
    assert c["blooms_ended"] == 2 and c["blooms_ended_never_sampled"] == 0  # t1 ≤ 1800 only
    assert c["first_sample_after_s_per_bloom"]["n"] == 2
    assert c["storm_migration"]["all_arrived"] == 2
    k = s["allocation"]["kemna"]["storm_migration"]
    assert k["with_storm_signal"] == 2 and k["failed_seeds"] == [0]
    m = s["migration"]
    assert m["dynamic_attention_true"]["all_arrived"] == 1
    assert m["dynamic_attention_false"]["failed_seeds"] == [0]
    text = format_seek_sample(s)
    assert "cbpa lower in 1/2 seeds" in text and "arrived in 0/1 runs" in text
