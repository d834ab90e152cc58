"""The Dask sweep (examples/sweep/sweep.py): the same cases give the same
numbers on a LocalCluster as run serially, bit for bit; the payload edit
changes only the payload; a diverging case is reported with its time and the
FMU's reason."""
import math
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "examples" / "sweep"))
import sweep  # noqa: E402

SCENE = ROOT / "examples" / "two_link_planar" / "scene.toml"
SCRIPTS = str(SCENE.parent)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return sweep.build_fmus(str(SCENE), "tip", [0.5, 2.0], str(tmp_path_factory.mktemp("sweep")))


def test_payload_edit_changes_only_the_payload_mass():
    import tomllib

    text = SCENE.read_text()
    a, b = tomllib.loads(text), tomllib.loads(sweep.scene_with_payload(text, "tip", 1.75))
    tip = [i for i, m in enumerate(a["masses"]) if m["node"] == "tip"][0]
    assert b["masses"][tip]["m"] == 1.75 and a["masses"][tip]["m"] != 1.75
    b["masses"][tip]["m"] = a["masses"][tip]["m"]
    assert a == b
    with pytest.raises(ValueError, match="no \\[\\[masses\\]\\] entry at node `nowhere`"):
        sweep.scene_with_payload(text, "nowhere", 1.0)


def test_local_cluster_sweep_equals_serial_bit_for_bit(fmus):
    from distributed import Client, LocalCluster

    omegas, payloads, t_end = [6.0, 12.0], [0.5, 2.0], 0.15
    serial = sweep.run_serial(fmus, omegas, payloads, "perturbation", t_end, 1e-3, SCRIPTS)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            parallel = sweep.run_dask(client, fmus, omegas, payloads, "perturbation", t_end, 1e-3, SCRIPTS,
                                      show_progress=False)
    assert len(serial) == len(parallel) == 4
    for s, p in zip(serial, parallel):
        for k in sweep.FIELDS:
            same = (s[k] == p[k]) or (isinstance(s[k], float) and math.isnan(s[k]) and math.isnan(p[k]))
            assert same, f"{k}: serial {s[k]!r} vs dask {p[k]!r}"
    # the runs are real closed loops: distinct payloads give distinct deviations
    assert serial[0]["max_tip"] != serial[1]["max_tip"] and serial[0]["max_tip"] > 0


def test_diverging_case_reports_time_and_reason(fmus):
    # ω_b = 200 rad/s at a 1 ms step destabilises the sampled loop within a few steps
    r = sweep.run_serial(fmus, [200.0], [0.5], "perturbation", 0.2, 1e-3, SCRIPTS)[0]
    assert r["diverged"] and 0 < r["failed_at"] < 0.2
    assert r["reason"]
    assert math.isfinite(r["max_tip"])
