"""The closed loop of the examples around a mechanism FMU, through fmpy.

One module shared by the examples' importers (examples/two_link_planar/
closed_loop.py, examples/arm3d/closed_loop.py, the tests): the logger
callbacks, the fidelity enumeration and the sampled decoupled PID loop.

The FMU applies the nominal rigid-link feedforward u0(t) itself; its inputs
du[i] [N m] are the torque perturbations, its outputs de[i] = e − e0(t) [rad]
the joint deviations and tip.dx, tip.dy (tip.dz in a spatial scene) [m] the
tip deviations from the nominal rigid tip. The controller (method.md §7.2,
slides 15–17) is

    δu = −M̄ee0(t) H(s) δe,   H(s) = Kp + Ki/s + Kd s on each joint,
    Kp = ω_b², Kd = 2 ζ ω_b, Ki = Kp ω_b / 10  (unit-inertia gains),

in discrete form at the communication step h (δu held over the step): the
integral by the rectangle rule including the current sample,
Σ_{j≤k} δe_j h, the derivative by the backward difference (δe_k − δe_{k−1})/h,
zero at the first sample. M̄ee0(t) [kg m²] is read from the FMU outputs
Mee[i,j] (or from a caller's fallback for an FMU without them).

A proportional action inside the plant (FMU parameter Kp[i] ≠ 0 [N m/rad],
slide 17: the AMI's modal basis then holds the closed-loop joint modes) either
replaces the controller's own proportional term on that joint (default, as
slide 17 prescribes), or, with kp_split, is subtracted from the unchanged law,

    δu_k = −M̄ee0(t_k) v_k + diag(Kp[i]) δe_k,

so that plant + controller apply the same total law as without it (the
plant's spring acts on the continuous δe(t), the controller's share on the
sample δe_k held over the step).
"""
import shutil
import time
from ctypes import byref

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    free,
)


class FidelityUnavailable(ValueError):
    """The FMU's Fidelity enumeration lacks the requested item."""


def gains(omega_b=12.0, zeta=0.8):
    """Unit-inertia PID gains (Kp [s⁻²], Ki [s⁻³], Kd [s⁻¹]) for bandwidth ω_b [rad/s]."""
    kp = omega_b * omega_b
    return kp, kp * omega_b / 10.0, 2.0 * zeta * omega_b


def fidelity_item(md, name):
    """1-based item of `name` in the FMU's Fidelity enumeration."""
    for t in md.typeDefinitions:
        if t.name == "Fidelity":
            names = [i.name for i in t.items]
            if name in names:
                return names.index(name) + 1
            raise FidelityUnavailable(f"fidelity `{name}` is not offered by this FMU (items: {', '.join(names)})")
    raise FidelityUnavailable("the FMU has no Fidelity enumeration")


# fmpy's native logger proxy (fmpy.logging.addLoggerProxy: it formats the
# variadic message and calls the Python logger) keeps ONE process-wide pointer
# to the last Python logger registered with it. A logger that is garbage
# collected while that pointer still refers to it crashes the process at the
# next message of any FMU (fmpy's default callbacks go through the same
# proxy). So there is one logger for the whole process, never freed, and it
# routes each message by the callbacks' componentEnvironment to the list of
# the run that registered it (messages of other FMUs are printed as fmpy does).
_ROUTES = {}
_NEXT_KEY = [1]


def _route(env, name, status, category, message):
    text = message.decode(errors="replace") if message else ""
    sink = _ROUTES.get(env or 0)
    if sink is None:
        label = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"][status] if 0 <= status < 6 else status
        print(f"[{label}] {text}")
    else:
        sink.append((status, category.decode() if category else "", text))


_LOGGER = fmi2CallbackLoggerTYPE(_route)


def callbacks(messages):
    """fmi2CallbackFunctions whose logger appends (status, category, message) to `messages`
    (until release(cb))."""
    key = _NEXT_KEY[0]
    _NEXT_KEY[0] += 1
    _ROUTES[key] = messages
    cb = fmi2CallbackFunctions()
    cb.logger = _LOGGER
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = key
    try:
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(byref(cb))
    except Exception:
        pass
    return cb


def release(cb):
    """Stop routing the messages of `cb` (after fmi2FreeInstance)."""
    _ROUTES.pop(cb.componentEnvironment or 0, None)


def set_start(fmu, md, vr, params):
    """Set start values {name: value} by the variable's type (Real, Integer/Enumeration, Boolean)."""
    types = {v.name: v.type for v in md.modelVariables}
    for name, value in params.items():
        if name not in vr:
            raise FidelityUnavailable(f"the FMU has no variable `{name}`")
        t = types[name]
        if t == "Real":
            fmu.setReal([vr[name]], [float(value)])
        elif t in ("Integer", "Enumeration"):
            fmu.setInteger([vr[name]], [int(value)])
        elif t == "Boolean":
            fmu.setBoolean([vr[name]], [bool(value)])
        else:
            raise ValueError(f"variable `{name}` of type {t} cannot be set")


def run(fmu_path, fidelity="perturbation", modes=None, h=1e-3, t_end=None, omega_b=12.0, zeta=0.8,
        stop_on_failure=False, params=None, mee_fallback=None, instance_name="closed_loop", kp_split=False):
    """Run the closed loop; return a dict with the time series and summary figures.

    h [s] communication step, t_end [s] (default: the FMU's default experiment),
    omega_b [rad/s] bandwidth, zeta damping ratio; params: further start values
    {name: value} set in initialization mode (e.g. {"Kp[1]": 276.8,
    "modeCorrection": 1}); mee_fallback(unzipdir) -> callable t -> M̄ee0 rows,
    for an FMU without Mee[i,j] outputs. A failing fmi2DoStep (fmi2Discard:
    e.g. a diverging loop) raises FMICallException, unless stop_on_failure:
    then the run ends there and the result's `failure` is (t [s] of the failed
    step, the FMU's last message); else `failure` is None. `cpu_time` [s] is
    the process CPU time of the stepping loop (controller and fmpy calls
    included), `wall_time` [s] its wall time. `points`: the deviations
    (P.dx, P.dy[, P.dz]) of every output point per communication point;
    `chosen`: the FMU's (chosenFidelity, chosenModes, chosenModeCorrection,
    tipErrorEstimate) after initialisation (None if it has none).
    """
    params = dict(params or {})
    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    start = {v.name: v.start for v in md.modelVariables}
    n = sum(1 for v in vr if v.startswith("du["))
    if t_end is None:
        t_end = float(md.defaultExperiment.stopTime)
    item = fidelity_item(md, fidelity)
    if modes is not None:
        if "modes" not in vr:
            raise FidelityUnavailable("the FMU has no `modes` parameter")
        params["modes"] = int(modes)
    kp, ki, kd = gains(omega_b, zeta)
    # Proportional action inside the plant (slide 17): omit it here.
    kp_plant = [float(params.get(f"Kp[{i + 1}]", start.get(f"Kp[{i + 1}]")) or 0.0) for i in range(n)]
    kp_joint = [kp if kp_split or kp_plant[i] == 0.0 else 0.0 for i in range(n)]
    # kp_split: the controller keeps its whole law and subtracts the plant's
    # proportional action, δu = −M̄ee0 v + diag(Kp_plant) δe.
    kp_back = kp_plant if kp_split else [0.0] * n
    has_mee = all(f"Mee[{i + 1},{j + 1}]" in vr for i in range(n) for j in range(n))
    mee_vr = [vr[f"Mee[{i + 1},{j + 1}]"] for i in range(n) for j in range(n)] if has_mee else None
    unzipdir = extract(fmu_path)
    if not has_mee and mee_fallback is None:
        shutil.rmtree(unzipdir, ignore_errors=True)
        raise FidelityUnavailable("the FMU has no Mee[i,j] outputs and no fallback was given")
    rigid = None if has_mee else mee_fallback(unzipdir)
    de_vr = [vr[f"de[{i + 1}]"] for i in range(n)]
    du_vr = [vr[f"du[{i + 1}]"] for i in range(n)]
    tip_names = [c for c in ("tip.dx", "tip.dy", "tip.dz") if c in vr]
    tip_vr = [vr[c] for c in tip_names]
    point_vr = [v.valueReference for v in md.modelVariables
                if v.causality == "output" and v.name.rsplit(".", 1)[-1] in ("dx", "dy", "dz")]
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzipdir,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=instance_name,
    )
    messages = []
    cb = callbacks(messages)
    failure = None
    try:
        fmu.instantiate(callbacks=cb)
        fmu.setupExperiment(startTime=0.0, stopTime=t_end)
        fmu.enterInitializationMode()
        fmu.setInteger([vr["fidelity"]], [item])
        set_start(fmu, md, vr, params)
        fmu.exitInitializationMode()
        chosen = None
        if "chosenFidelity" in vr:
            c_f, c_n, c_c, c_e = fmu.getReal([vr[k] for k in ("chosenFidelity", "chosenModes",
                                                              "chosenModeCorrection", "tipErrorEstimate")])
            chosen = (int(c_f), int(c_n), int(c_c), c_e)
        points = []
        steps = int(round(t_end / h))
        integral = [0.0] * n
        prev = [0.0] * n
        rows = []
        wall0 = time.perf_counter()
        cpu0 = time.process_time()
        for k in range(steps + 1):
            t = k * h
            de = fmu.getReal(de_vr)
            tip = fmu.getReal(tip_vr)
            if has_mee:
                m = fmu.getReal(mee_vr)
                mee = [m[i * n:(i + 1) * n] for i in range(n)]
            else:
                mee = rigid(t)
            v = []
            for i in range(n):
                integral[i] += de[i] * h
                d = 0.0 if k == 0 else (de[i] - prev[i]) / h
                v.append(kp_joint[i] * de[i] + ki * integral[i] + kd * d)
            du = [kp_back[i] * de[i] - sum(mee[i][j] * v[j] for j in range(n)) for i in range(n)]
            prev = list(de)
            rows.append((t, list(de), du if k < steps else [0.0] * n, list(tip)))
            points.append(fmu.getReal(point_vr))
            if k == steps:
                break
            fmu.setReal(du_vr, du)
            try:
                fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            except FMICallException as e:
                if not stop_on_failure:
                    raise
                reason = messages[-1][2] if messages else str(e)
                failure = (t, reason)
                rows[-1] = (t, list(de), [0.0] * n, list(tip))
                break
        cpu = time.process_time() - cpu0
        wall = time.perf_counter() - wall0
        if failure is None:
            fmu.terminate()
    finally:
        fmu.freeInstance()
        release(cb)
        shutil.rmtree(unzipdir, ignore_errors=True)
    max_de = max((abs(x) for r in rows for x in r[1]), default=0.0)
    max_tip = max(abs(x) for r in rows for x in r[3])
    return dict(
        t=[r[0] for r in rows],
        de=[r[1] for r in rows],
        du=[r[2] for r in rows],
        tip=[r[3] for r in rows],
        tip_names=tip_names,
        max_de=max_de,
        max_tip=max_tip,
        final_de=rows[-1][1],
        final_tip=rows[-1][3],
        steps=steps,
        wall_time=wall,
        cpu_time=cpu,
        fidelity=fidelity,
        modes=modes,
        mee_source="FMU outputs Mee[i,j]" if has_mee else "the caller's rigid-link fallback (FMU has no Mee outputs)",
        gains=(kp, ki, kd),
        kp_plant=kp_plant,
        failure=failure,
        points=points,
        chosen=chosen,
    )


def write_csv(r, path, time_column="t", fmt=repr):
    """The run's time series: time, de[i] [rad], du[i] [N m], the tip deviations [m]
    (numbers written by fmt: repr round-trips exactly)."""
    n = len(r["de"][0])
    with open(path, "w") as f:
        cols = [time_column] + [f"de[{i + 1}]" for i in range(n)] + [f"du[{i + 1}]" for i in range(n)] + r["tip_names"]
        f.write(",".join(cols) + "\n")
        for t, de, du, tip in zip(r["t"], r["de"], r["du"], r["tip"]):
            f.write(",".join(fmt(x) for x in [t, *de, *du, *tip]) + "\n")
