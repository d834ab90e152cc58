"""The speed-versus-accuracy chart (slide 21): `flexplant chart` writes CSV and
SVG, `examples/chart.py` turns the CSV into a PNG."""
import csv
import subprocess
import sys

from conftest import ROOT


def test_chart_command_writes_csv_svg_and_png_with_error_falling_with_modes(tmp_path):
    out = tmp_path / "chart"
    cmd = ["cargo", "run", "--quiet", "--release", "--bin", "flexplant", "--",
           "chart", str(ROOT / "examples" / "one_link" / "scene.toml"),
           "--out", str(out), "--t-end", "9", "--max-modes", "5"]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    rows = list(csv.DictReader(open(out / "chart.csv")))
    methods = {r["method"] for r in rows}
    assert {"nonlinear", "perturbation", "ami-mdm", "ami-mam"} <= methods
    mam = {int(r["modes"]): float(r["err_vs_perturbation_m"]) for r in rows if r["method"] == "ami-mam"}
    mdm = {int(r["modes"]): float(r["err_vs_perturbation_m"]) for r in rows if r["method"] == "ami-mdm"}
    assert sorted(mam) == [1, 2, 3, 4, 5]
    # The error against the full perturbation model falls with the number of
    # modes, and the mode-acceleration output beats mode displacement at n = 1.
    assert mam[5] < mam[1] and mdm[5] < mdm[1]
    assert mam[1] < mdm[1]
    # Against the nonlinear run, the perturbation's position error is mostly
    # the second-order foreshortening of the deflected beam (v²/L-like); its
    # transverse (tip.v) error is far smaller.
    pert = next(r for r in rows if r["method"] == "perturbation")
    assert float(pert["err_v_vs_nonlinear_m"]) < 0.2 * float(pert["err_vs_nonlinear_m"]), pert
    # The transverse error against the perturbation falls with the modes too.
    mam_v = {int(r["modes"]): float(r["err_v_vs_perturbation_m"]) for r in rows if r["method"] == "ami-mam"}
    assert mam_v[5] < mam_v[1]
    assert all(float(r["cpu_s"]) > 0 for r in rows)
    assert (out / "chart.svg").read_text().lstrip().startswith("<")
    p = subprocess.run([sys.executable, str(ROOT / "examples" / "chart.py"), str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    png = (out / "chart.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
