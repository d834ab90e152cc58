#!/usr/bin/env python3
"""Parameter sweep on Dask: controller bandwidth × payload mass, closed loop.

usage: sweep.py [--scene SCENE] [--omega-b W,W,...] [--payload M,M,...]
                [--payload-node NODE] [--fidelity F] [--t-end T] [--step H]
                [--workers N | --scheduler ADDRESS | --serial] [--out DIR]

Every case (ω_b, payload) is one closed-loop run of the scene's own
closed_loop.py (the script `examples/run.sh` runs) around one FMU instance, in
a Dask worker process. By default the sweep starts a `LocalCluster` with
`--workers` processes (one thread each); `--scheduler ADDRESS` runs the same
code unchanged on an existing cluster (the FMUs and the closed-loop script are
shipped to the workers, nothing needs to be installed there but fmpy);
`--serial` runs the cases one after the other in this process (the reference
the Dask results equal bit for bit).

The payload is the mass `m` [kg] of the scene's `[[masses]]` entry at node
`--payload-node` (default `tip`). Until the FMU exposes the payload as a
parameter, the sweep builds one FMU per payload with fmu-build from a copy of
the scene (written under OUT/scenes/) in which only that mass differs.

Writes OUT/sweep.csv (one row per case: omega_b [rad/s], payload [kg],
fidelity, max_tip [m], max_de [rad], diverged, failed_at [s], reason) and
OUT/sweep.png (heat maps of the maximum tip deviation and of stability:
diverged cases marked with the time of the failed step).
"""
import argparse
import csv
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib

ROOT = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def parse_list(text):
    return [float(x) for x in text.split(",") if x.strip()]


def scene_with_payload(scene_text, node, mass):
    """The scene text with the `m` of the `[[masses]]` entry at `node` set to `mass` [kg].

    Raises ValueError if the scene has no such entry or no `m` line in it.
    """
    spec = tomllib.loads(scene_text)
    entries = spec.get("masses", [])
    index = next((i for i, e in enumerate(entries) if e.get("node") == node), None)
    if index is None:
        raise ValueError(f"the scene has no [[masses]] entry at node `{node}` (--payload-node)")
    headers = [m.start() for m in re.finditer(r"(?m)^\[\[masses\]\]", scene_text)]
    start = headers[index]
    nxt = re.compile(r"(?m)^\[").search(scene_text, start + 1)
    end = nxt.start() if nxt else len(scene_text)
    block, n = re.subn(r"(?m)^m\s*=\s*[^#\n]*", f"m = {mass!r} ", scene_text[start:end], count=1)
    if n != 1:
        raise ValueError(f"the [[masses]] entry at node `{node}` has no `m = ...` line")
    text = scene_text[:start] + block + scene_text[end:]
    if tomllib.loads(text)["masses"][index]["m"] != mass:
        raise ValueError("internal: the payload substitution did not take")
    return text


def build_fmus(scene, node, payloads, out):
    """One FMU per payload mass; returns {payload: FMU bytes}."""
    with open(scene, encoding="utf-8") as f:
        text = f.read()
    src = os.path.dirname(os.path.abspath(scene))
    fmus = {}
    for m in payloads:
        d = os.path.join(out, "scenes", f"payload_{m:g}")
        os.makedirs(d, exist_ok=True)
        for name in os.listdir(src):  # data files the scene names, relative to it
            p = os.path.join(src, name)
            if os.path.isfile(p):
                shutil.copy2(p, d)
        path = os.path.join(d, os.path.basename(scene))
        with open(path, "w", encoding="utf-8") as f:
            f.write(scene_with_payload(text, node, m))
        fmu = os.path.join(d, "plant.fmu")
        subprocess.run(
            ["cargo", "run", "--release", "-q", "-p", "fmu-build", "--", path, "-o", fmu],
            cwd=ROOT, check=True,
        )
        with open(fmu, "rb") as f:
            fmus[m] = f.read()
    return fmus


def case(fmu_bytes, omega_b, payload, fidelity, t_end, h):
    """One closed-loop run (in whatever process calls it); a result row as a dict."""
    import closed_loop  # shipped to the workers by the sweep

    d = tempfile.mkdtemp(prefix="flexplant_sweep_")
    try:
        path = os.path.join(d, "plant.fmu")
        with open(path, "wb") as f:
            f.write(fmu_bytes)
        r = closed_loop.run(path, fidelity=fidelity, h=h, t_end=t_end, omega_b=omega_b, stop_on_failure=True)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    fail = r["failure"]
    return dict(
        omega_b=omega_b,
        payload=payload,
        fidelity=fidelity,
        max_tip=r["max_tip"],
        max_de=r["max_de"],
        diverged=fail is not None,
        failed_at=fail[0] if fail else math.nan,
        reason=fail[1] if fail else "",
    )


def cases(omegas, payloads):
    return [(w, m) for w in omegas for m in payloads]


def run_serial(fmus, omegas, payloads, fidelity, t_end, h, script_dir):
    sys.path.insert(0, script_dir)
    rows = []
    todo = cases(omegas, payloads)
    for k, (w, m) in enumerate(todo):
        rows.append(case(fmus[m], w, m, fidelity, t_end, h))
        print(f"\rsweep: {k + 1}/{len(todo)} cases", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    return rows


def run_dask(client, fmus, omegas, payloads, fidelity, t_end, h, script_dir, show_progress=True):
    """The cases as Dask tasks on `client`, in case order."""
    from distributed import progress

    shared_loop = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "fmi_loop.py")
    for p in [shared_loop] + [os.path.join(script_dir, n) for n in ("rigid_two_link.py", "closed_loop.py")]:
        if os.path.exists(p):
            client.upload_file(p)
    shared = {m: client.scatter(b, broadcast=True) for m, b in fmus.items()}
    futures = [
        client.submit(case, shared[m], w, m, fidelity, t_end, h, key=f"case-w{w:g}-m{m:g}-{fidelity}", pure=False)
        for w, m in cases(omegas, payloads)
    ]
    if show_progress:
        progress(futures)
        print(file=sys.stderr)
    return client.gather(futures)


FIELDS = ["omega_b", "payload", "fidelity", "max_tip", "max_de", "diverged", "failed_at", "reason"]


def write_csv(rows, path):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([
            "omega_b [rad/s]", "payload [kg]", "fidelity", "max_tip [m]", "max_de [rad]",
            "diverged", "failed_at [s]", "reason",
        ])
        for r in rows:
            w.writerow([repr(r[k]) if isinstance(r[k], float) else r[k] for k in FIELDS])


def plot(rows, omegas, payloads, title, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    import numpy as np

    grid = {(r["omega_b"], r["payload"]): r for r in rows}
    tip = np.array([[grid[(w, m)]["max_tip"] * 1e3 for m in payloads] for w in omegas])
    bad = np.array([[grid[(w, m)]["diverged"] for m in payloads] for w in omegas])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    shown = np.ma.masked_array(tip, mask=bad | ~(tip > 0))
    norm = LogNorm(vmin=shown.min(), vmax=shown.max()) if shown.count() else None
    a1.set_facecolor("0.85")
    im = a1.imshow(shown, origin="lower", aspect="auto", cmap="viridis", norm=norm)
    fig.colorbar(im, ax=a1, label="max |tip deviation| [mm] (log)")
    a1.set_title("max tip deviation of the stable runs (grey: diverged)")
    stable = [[0.0 if grid[(w, m)]["diverged"] else 1.0 for m in payloads] for w in omegas]
    a2.imshow(stable, origin="lower", aspect="auto", cmap="RdYlGn", vmin=0, vmax=1)
    a2.set_title("stability (red: diverged, at t)")
    for i, w in enumerate(omegas):
        for j, m in enumerate(payloads):
            r = grid[(w, m)]
            a1.text(j, i, "diverged" if r["diverged"] else f"{tip[i][j]:.3g}", ha="center", va="center",
                    color="k" if r["diverged"] else "w", fontsize=8)
            a2.text(j, i, f"t={r['failed_at']:.3g} s" if r["diverged"] else "stable",
                    ha="center", va="center", fontsize=8)
    for a in (a1, a2):
        a.set_xticks(range(len(payloads)), [f"{m:g}" for m in payloads])
        a.set_yticks(range(len(omegas)), [f"{w:g}" for w in omegas])
        a.set_xlabel("payload mass [kg]")
        a.set_ylabel("controller bandwidth ω_b [rad/s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scene", default=os.path.join(ROOT, "examples", "two_link_planar", "scene.toml"),
                   help="scene whose directory holds closed_loop.py (default: the planar two-link arm)")
    p.add_argument("--omega-b", default="6,12,24,48", help="controller bandwidths ω_b [rad/s], comma-separated")
    p.add_argument("--payload", default="0.25,0.5,1,2", help="payload masses [kg], comma-separated")
    p.add_argument("--payload-node", default="tip", help="node of the payload's [[masses]] entry")
    p.add_argument("--fidelity", default="perturbation", help="FMU fidelity of every case")
    p.add_argument("--t-end", type=float, default=None, help="end time [s] (default: the FMU's)")
    p.add_argument("--step", type=float, default=1e-3, help="communication step [s]")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes (default 2)")
    g.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler")
    g.add_argument("--serial", action="store_true", help="no Dask: every case in this process")
    p.add_argument("--out", default=os.path.join(ROOT, "target", "sweep"), help="output directory")
    a = p.parse_args(argv)
    omegas, payloads = parse_list(a.omega_b), parse_list(a.payload)
    if not omegas or not payloads:
        p.error("--omega-b and --payload need at least one value each")
    os.makedirs(a.out, exist_ok=True)
    script_dir = os.path.dirname(os.path.abspath(a.scene))
    if not os.path.exists(os.path.join(script_dir, "closed_loop.py")):
        p.error(f"{script_dir} has no closed_loop.py")
    try:
        fmus = build_fmus(a.scene, a.payload_node, payloads, a.out)
    except (ValueError, OSError, tomllib.TOMLDecodeError) as e:
        print(f"sweep: {a.scene}: {e}", file=sys.stderr)
        return 2
    except subprocess.CalledProcessError as e:
        print(f"sweep: fmu-build failed ({e})", file=sys.stderr)
        return 2
    wall0 = time.perf_counter()
    if a.serial:
        rows = run_serial(fmus, omegas, payloads, a.fidelity, a.t_end, a.step, script_dir)
        how = "serial"
    else:
        from distributed import Client, LocalCluster

        if a.scheduler:
            client, cluster, how = Client(a.scheduler), None, f"scheduler {a.scheduler}"
        else:
            cluster = LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client, how = Client(cluster), f"LocalCluster, {a.workers} workers"
        try:
            rows = run_dask(client, fmus, omegas, payloads, a.fidelity, a.t_end, a.step, script_dir)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    wall = time.perf_counter() - wall0
    name = os.path.basename(script_dir)
    write_csv(rows, os.path.join(a.out, "sweep.csv"))
    plot(rows, omegas, payloads, f"{name}: closed loop, ω_b × payload ({a.fidelity})",
         os.path.join(a.out, "sweep.png"))
    bad = [r for r in rows if r["diverged"]]
    print(f"sweep: {len(rows)} cases ({how}) in {wall:.1f} s wall; {len(bad)} diverged")
    for r in bad:
        print(f"  ω_b {r['omega_b']:g} rad/s, payload {r['payload']:g} kg: failed at t = {r['failed_at']:g} s: {r['reason']}")
    print(f"sweep: wrote {os.path.join(a.out, 'sweep.csv')} and {os.path.join(a.out, 'sweep.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
