#!/usr/bin/env python3
"""Parameter sweep on Dask: controller bandwidth × payload mass, closed loop.

usage: sweep.py [--scene SCENE] [--omega-b W,W,...] [--payload M,M,...]
                [--payload-param NAME] [--fidelity F] [--modes N] [--t-end T]
                [--step H] [--workers N | --scheduler ADDRESS | --serial]
                [--out DIR]

Default: the spatial flexible two-link arm (examples/arm3d/scene.toml) in
the closed loop of examples/arm3d/closed_loop.py (u0(t) inside the FMU, the
decoupled PID δu = −M̄ee0 H(s) δe of examples/fmi_loop.py); `--scene
examples/two_link_planar/scene.toml` sweeps the planar arm with its
closed_loop.py. Every case (ω_b, payload) is one closed-loop run around one
FMU instance, in a Dask worker process.

ONE FMU is built (fmu-build, once); the payload is its tunable parameter
`masses.tip.m` [kg] (the scene's `[fmu] parameters`; `--payload-param`
names another), set as a start value in initialisation mode of each case's
instance. By default the sweep starts a `LocalCluster` with `--workers`
processes (one thread each); `--scheduler ADDRESS` runs the same code
unchanged on an existing cluster (the FMU and the closed-loop scripts travel
with the tasks as data; a worker needs fmpy and numpy, nothing of this
repository); `--serial` runs the same cases with the same function one
after the other in this process (the reference the Dask results equal bit
for bit).

Writes OUT/sweep.csv (one row per case: omega_b [rad/s], payload [kg],
fidelity, max_tip [m] = max over time of |r_tip − r_tip,nominal| (the
Euclidean norm of tip.dx, tip.dy[, tip.dz]), max_de [rad] = max |δe_i|,
diverged, failed_at [s] (the time of the failed step), reason (the FMU's
message)), OUT/sweep_tip.png (heat map of max_tip over the stable cases)
and OUT/sweep_stability.png (stable / diverged, each diverged case marked
with its time and a numbered reason listed under the map).
"""
import argparse
import csv
import hashlib
import importlib.util
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import uuid

ROOT = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
EXAMPLES = os.path.join(ROOT, "examples")
DEFAULT_SCENE = os.path.join(EXAMPLES, "arm3d", "scene.toml")
FIELDS = ["omega_b", "payload", "fidelity", "max_tip", "max_de", "diverged", "failed_at", "reason"]


def parse_list(text):
    return [float(x) for x in text.split(",") if x.strip()]


def build_fmu(scene, out):
    """The scene's FMU, built once with fmu-build into the directory OUT (OUT/plant.fmu); returns its bytes."""
    os.makedirs(out, exist_ok=True)
    fmu = os.path.join(out, "plant.fmu")
    subprocess.run(["cargo", "run", "--release", "-q", "-p", "fmu-build", "--", scene, "-o", fmu],
                   cwd=ROOT, check=True)
    with open(fmu, "rb") as f:
        return f.read()


def payload_parameter(fmu_path, name):
    """`name` if the FMU has it as a tunable Real parameter, else ValueError naming the ones it has."""
    from fmpy import read_model_description

    md = read_model_description(fmu_path)
    params = [v.name for v in md.modelVariables
              if v.causality == "parameter" and v.type == "Real" and v.name.startswith(("masses.", "links.", "beams."))]
    if name not in params:
        raise ValueError(f"the FMU has no physics parameter `{name}` (it has: {', '.join(params) or 'none'}; "
                         "add it to the scene's [fmu] parameters, e.g. \"masses.tip.m\")")
    return name


def loop_bundle(scene):
    """The closed-loop scripts of `scene` as data, {relative path: source}: examples/fmi_loop.py
    and the .py files beside the scene (its closed_loop.py and what it imports)."""
    d = os.path.dirname(os.path.abspath(scene))
    if not os.path.exists(os.path.join(d, "closed_loop.py")):
        raise ValueError(f"{d} has no closed_loop.py")
    files = {"examples/fmi_loop.py": os.path.join(EXAMPLES, "fmi_loop.py")}
    for n in sorted(os.listdir(d)):
        if n.endswith(".py"):
            files[f"examples/{os.path.basename(d)}/{n}"] = os.path.join(d, n)
    bundle = {}
    for rel, path in files.items():
        with open(path, encoding="utf-8") as f:
            bundle[rel] = f.read()
    return bundle


# Per process (the serial run, or one Dask worker): the FMU file and the
# loaded closed-loop module of each content hash, written and imported once.
_CACHE = {}


def _digest(*parts):
    h = hashlib.sha256()
    for p in parts:
        h.update(p if isinstance(p, bytes) else p.encode())
    return h.hexdigest()[:16]


def _materialise(fmu_bytes, bundle):
    """(FMU path, closed_loop module) in this process for the FMU and the scripts."""
    fkey = _digest(fmu_bytes)
    bkey = _digest(*[k + "\0" + v for k, v in sorted(bundle.items())])
    if "dir" not in _CACHE:
        _CACHE["dir"] = tempfile.mkdtemp(prefix="flexplant_sweep_")
        import atexit

        atexit.register(shutil.rmtree, _CACHE["dir"], True)
    base = _CACHE["dir"]
    if ("fmu", fkey) not in _CACHE:
        path = os.path.join(base, f"plant_{fkey}.fmu")
        with open(path, "wb") as f:
            f.write(fmu_bytes)
        _CACHE[("fmu", fkey)] = path
    if ("loop", bkey) not in _CACHE:
        root = os.path.join(base, f"scripts_{bkey}")
        for rel, text in bundle.items():
            p = os.path.join(root, *rel.split("/"))
            os.makedirs(os.path.dirname(p), exist_ok=True)
            with open(p, "w", encoding="utf-8") as f:
                f.write(text)
        script = next(os.path.join(root, *r.split("/")) for r in bundle if r.endswith("/closed_loop.py"))
        spec = importlib.util.spec_from_file_location(f"flexplant_sweep_loop_{bkey}", script)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        _CACHE[("loop", bkey)] = module
    return _CACHE[("fmu", fkey)], _CACHE[("loop", bkey)]


def case(fmu_bytes, bundle, omega_b, payload, param, fidelity, modes, t_end, h):
    """One closed-loop run (in whatever process calls it) of the scene's
    closed_loop.run with `param` = payload [kg]; a result row as a dict (FIELDS)."""
    path, loop = _materialise(fmu_bytes, bundle)
    r = loop.run(path, fidelity=fidelity, modes=modes, h=h, t_end=t_end, omega_b=omega_b,
                 params={param: payload}, stop_on_failure=True)
    fail = r["failure"]
    return dict(
        omega_b=omega_b,
        payload=payload,
        fidelity=fidelity,
        max_tip=max(math.sqrt(sum(x * x for x in tip)) for tip in r["tip"]),
        max_de=r["max_de"],
        diverged=fail is not None,
        failed_at=fail[0] if fail else math.nan,
        reason=fail[1] if fail else "",
    )


def cases(omegas, payloads):
    return [(w, m) for w in omegas for m in payloads]


def run_serial(fmu_bytes, bundle, omegas, payloads, param, fidelity, modes, t_end, h, show_progress=True):
    """The cases one after the other in this process, in case order."""
    rows = []
    todo = cases(omegas, payloads)
    for k, (w, m) in enumerate(todo):
        rows.append(case(fmu_bytes, bundle, w, m, param, fidelity, modes, t_end, h))
        if show_progress:
            print(f"\rsweep: {k + 1}/{len(todo)} cases", end="", file=sys.stderr, flush=True)
    if show_progress:
        print(file=sys.stderr)
    return rows


def run_dask(client, fmu_bytes, bundle, omegas, payloads, param, fidelity, modes, t_end, h, show_progress=True):
    """The cases as Dask tasks on `client` (one FMU instance each, in a worker
    process), in case order; the FMU and the scripts are scattered once."""
    from distributed import progress

    # hash=False: keys of this call's own (scattered by content, a second
    # sweep of the same FMU would share the key this call releases on return)
    fmu_f = client.scatter(fmu_bytes, broadcast=True, hash=False)
    bundle_f = client.scatter(bundle, broadcast=True, hash=False)
    # keys: readable, and unique per call (two sweeps on one client, or two
    # cases equal to 6 digits, must not share a future)
    run = uuid.uuid4().hex[:8]
    futures = [
        client.submit(case, fmu_f, bundle_f, w, m, param, fidelity, modes, t_end, h,
                      key=f"case-{k}-w{w:g}-m{m:g}-{fidelity}-{modes}-{run}", pure=False)
        for k, (w, m) in enumerate(cases(omegas, payloads))
    ]
    if show_progress:
        progress(futures)
        print(file=sys.stderr)
    return client.gather(futures)


def write_csv(rows, path):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([
            "omega_b [rad/s]", "payload [kg]", "fidelity", "max_tip [m]", "max_de [rad]",
            "diverged", "failed_at [s]", "reason",
        ])
        for r in rows:
            w.writerow([repr(r[k]) if isinstance(r[k], float) else r[k] for k in FIELDS])


def short_reason(text):
    """The kind of an FMU divergence message, for the map's legend: without the
    `fmi2DoStep: the plant diverged:` prefix, decimal numbers as `…`, ≤ 120 characters
    (the CSV keeps the message)."""
    for prefix in ("fmi2DoStep: ", "the plant diverged: "):
        if text.startswith(prefix):
            text = text[len(prefix):]
    text = re.sub(r"-?\d+\.\d*(?:e[-+]?\d+)?", "…", text)
    return text if len(text) <= 120 else text[:119] + "…"


def plot(rows, omegas, payloads, title, out):
    """OUT/sweep_tip.png and OUT/sweep_stability.png; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm

    grid = {(r["omega_b"], r["payload"]): r for r in rows}
    tip = np.array([[grid[(w, m)]["max_tip"] * 1e3 for m in payloads] for w in omegas])
    bad = np.array([[grid[(w, m)]["diverged"] for m in payloads] for w in omegas])

    def axes(a):
        a.set_xticks(range(len(payloads)), [f"{m:g}" for m in payloads])
        a.set_yticks(range(len(omegas)), [f"{w:g}" for w in omegas])
        a.set_xlabel("payload mass [kg]")
        a.set_ylabel("controller bandwidth ω_b [rad/s]")

    paths = []
    fig, a = plt.subplots(figsize=(6.8, 4.8))
    shown = np.ma.masked_array(tip, mask=bad | ~(tip > 0))
    # a log scale when the deviations span more than a decade
    log = shown.count() and shown.max() > 10 * shown.min()
    norm = LogNorm(vmin=shown.min(), vmax=shown.max()) if log else None
    a.set_facecolor("0.85")
    im = a.imshow(shown, origin="lower", aspect="auto", cmap="viridis", norm=norm)
    fig.colorbar(im, ax=a, label="max |tip deviation| [mm]" + (" (log)" if log else ""))
    for i in range(len(omegas)):
        for j in range(len(payloads)):
            a.text(j, i, "diverged" if bad[i][j] else f"{tip[i][j]:.3g}", ha="center", va="center",
                   color="k" if bad[i][j] else "w", fontsize=8)
    axes(a)
    a.set_title(f"{title}\nmax tip deviation of the stable runs [mm] (grey: diverged)", fontsize=9)
    fig.tight_layout()
    paths.append(os.path.join(out, "sweep_tip.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    reasons = []
    for r in rows:
        if r["diverged"] and short_reason(r["reason"]) not in reasons:
            reasons.append(short_reason(r["reason"]))
    # one reason per failing fidelity/mechanism is typical; list at most 6, the rest by number only
    fig, a = plt.subplots(figsize=(8.5, 4.8 + 0.22 * min(len(reasons), 6)))
    a.imshow(np.where(bad, 0.0, 1.0), origin="lower", aspect="auto", cmap="RdYlGn", vmin=0, vmax=1)
    for i, w in enumerate(omegas):
        for j, m in enumerate(payloads):
            r = grid[(w, m)]
            label = (f"t={r['failed_at']:.3g} s\n[{reasons.index(short_reason(r['reason'])) + 1}]"
                     if r["diverged"] else "stable")
            a.text(j, i, label, ha="center", va="center", fontsize=7)
    axes(a)
    a.set_title(f"{title}\nstability (red: diverged at t [s], reason [k] below)", fontsize=9)
    legend = "\n".join(f"[{k + 1}] {t}" for k, t in enumerate(reasons[:6]))
    if len(reasons) > 6:
        legend += f"\n… {len(reasons) - 6} more in sweep.csv"
    fig.tight_layout(rect=(0, 0.045 * min(len(reasons), 6) + 0.02, 1, 1))
    fig.text(0.01, 0.01, legend, fontsize=6, va="bottom", family="monospace")
    paths.append(os.path.join(out, "sweep_stability.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scene", default=DEFAULT_SCENE,
                   help="scene whose directory holds closed_loop.py (default: the spatial arm examples/arm3d)")
    p.add_argument("--omega-b", default="4,6,8,12,16,24", help="controller bandwidths ω_b [rad/s], comma-separated")
    p.add_argument("--payload", default="0,0.5,1,2,3,4", help="payload masses [kg], comma-separated")
    p.add_argument("--payload-param", default="masses.tip.m",
                   help="FMU parameter of the payload mass [kg] (default masses.tip.m)")
    p.add_argument("--fidelity", default="perturbation", choices=["nonlinear", "perturbation", "ami"],
                   help="FMU fidelity of every case (default perturbation)")
    p.add_argument("--modes", type=int, default=None, help="AMI modes (fidelity ami; default the script's)")
    p.add_argument("--t-end", type=float, default=None, help="end time [s] (default: the FMU's)")
    p.add_argument("--step", type=float, default=None,
                   help="communication step [s] (default: the FMU's DefaultExperiment stepSize)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes (default 2)")
    g.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler")
    g.add_argument("--serial", action="store_true", help="no Dask: every case in this process")
    p.add_argument("--out", default=os.path.join(ROOT, "target", "sweep"), help="output directory")
    a = p.parse_args(argv)
    omegas, payloads = parse_list(a.omega_b), parse_list(a.payload)
    if not omegas or not payloads:
        p.error("--omega-b and --payload need at least one value each")
    if a.modes is not None and a.fidelity != "ami":
        p.error("--modes applies to --fidelity ami only")
    os.makedirs(a.out, exist_ok=True)
    build_dir = tempfile.mkdtemp(prefix="flexplant_sweep_build_")
    fmu_path = os.path.join(build_dir, "plant.fmu")
    try:
        bundle = loop_bundle(a.scene)
        fmu_bytes = build_fmu(a.scene, build_dir)
        param = payload_parameter(fmu_path, a.payload_param)
        step = a.step
        if step is None:
            from fmpy import read_model_description

            step = float(read_model_description(fmu_path).defaultExperiment.stepSize)
    except (ValueError, OSError) as e:
        print(f"sweep: {a.scene}: {e}", file=sys.stderr)
        return 2
    except subprocess.CalledProcessError as e:
        print(f"sweep: fmu-build failed ({e})", file=sys.stderr)
        return 2
    finally:
        shutil.rmtree(build_dir, ignore_errors=True)
    args = (fmu_bytes, bundle, omegas, payloads, param, a.fidelity, a.modes, a.t_end, step)
    wall0 = time.perf_counter()
    if a.serial:
        rows = run_serial(*args)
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
            client.wait_for_workers(1)
            how += f", connected in {time.perf_counter() - wall0:.1f} s"
            wall0 = time.perf_counter()
            rows = run_dask(client, *args)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    wall = time.perf_counter() - wall0
    name = os.path.basename(os.path.dirname(os.path.abspath(a.scene)))
    write_csv(rows, os.path.join(a.out, "sweep.csv"))
    pngs = plot(rows, omegas, payloads, f"{name}: closed loop, ω_b × payload `{param}` ({a.fidelity}, h = {step:g} s)",
                a.out)
    bad = [r for r in rows if r["diverged"]]
    print(f"sweep: {len(rows)} cases ({how}) in {wall:.1f} s wall (the cases, from the first submission); "
          f"{len(bad)} diverged")
    for r in bad:
        print(f"  ω_b {r['omega_b']:g} rad/s, payload {r['payload']:g} kg: failed at t = {r['failed_at']:g} s: "
              f"{r['reason']}")
    print(f"sweep: wrote {os.path.join(a.out, 'sweep.csv')}, {', '.join(pngs)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
