"""OpenSim 4.6 StaticOptimization on the Seth 2019 shoulder model, posed like musclefit's problem.

    python benchmarks/seth_opensim_so.py [--trials ABD01 ABD21 FLX01 FLX21] [--frames N]
                                         [--modes quasistatic dynamic] [--out DIR] [--work DIR]

For every trial (noWeight model for the 0 kg trials, 2kgWeight model for the 2 kg ones,
the trial's IK file ``datasets/sources/seth2019/ik/<TRIAL>.mot``) this script

1. **prepares** the model and the kinematics (child process, OpenSim only):

   - reserves: the model's own CoordinateActuators are removed; every one of the six
     ``ground_thorax`` coordinates, ``elbow_flexion`` and ``pro_sup`` gets a *strong*
     reserve ``<coord>_reserve`` (optimal force ``--strong-reserve``, 1000 N m or N, so
     its cost ``(tau / 1000)^2`` is nil next to the muscles': these generalized forces are
     free, as they are for musclefit's fixed thorax and rigidly lumped forearm; 1e4 makes
     Ipopt fail at many frames, "restoration failed"), every shoulder coordinate
     (clavicle 2, scapulothoracic 4, glenohumeral 3) a *weak* one (``--shoulder-reserve``,
     0.01 N m: a 0.01 N m reserve costs as much as a fully active muscle, so reserves stay
     ~1e-5 N m unless the muscles cannot balance the load; 0 = no shoulder reserves);
   - the coordinates: OpenSim's own AnalyzeTool pipeline (pad by half the trial, 3rd-order
     Butterworth low-pass at ``--lowpass`` Hz run forwards and backwards, then
     ``Model.assemble`` with the AC PointConstraint enforced), written to ``q.mot``;
   - the generalized speeds: ``u = N(q)^-1 dq/dt`` (``dq/dt`` by OpenSim's quintic GCV
     spline, ``N`` the kinematic coupling matrix of Simbody), written to
     ``u_dynamic.sto``, and all-zero speeds ``u_zero.sto``. The AnalyzeTool itself takes
     ``u = dq/dt``, which is wrong for the Seth model's ScapulothoracicJoint (a Simbody
     Ellipsoid mobilizer, whose speeds are angular-velocity components): with the AC
     constraint enforced its target accelerations are then inconsistent and OpenSim's SO
     fails at every frame (measured here on a stretch of every trial, ``opensim_default``).

2. runs ``python -m musclefit.crosscheck.opensim_ref static-opt`` (AnalyzeTool +
   StaticOptimization, activation exponent 2, muscle physiology on, then a JointReaction
   pass) on ``q.mot`` with ``--speeds``, ``--lowpass 0`` and the AC constraint enforced,
   once per mode:

   - ``quasistatic``: ``u_zero.sto``, so velocities and target accelerations are exactly 0
     (force-velocity multiplier 1): gravity against muscles, reserves and reactions;
   - ``dynamic``: ``u_dynamic.sto``, the trial's real velocities and accelerations (the
     accelerations are the spline derivatives of ``u``, as in OpenSim's SO).

3. **replays** every frame (child process): the same states, every actuator overridden by
   its optimised force (what OpenSim's JointReaction does), realised to accelerations, to
   read the muscle strengths OpenSim used (force at activation 1), the acceleration
   residuals, the glenohumeral reaction on the humerus in the thorax and scapula frames,
   the sternoclavicular and scapulothoracic joint reactions and the AC constraint force.

Writes ``benchmarks/results/seth_opensim_so/<TRIAL>.csv.gz`` (one row per mode and frame),
``<TRIAL>.json`` (what was run and the timings), ``benchmarks/results/seth_opensim_so.md``
(the summary table); ``benchmarks/results/seth_opensim_so/README.md`` documents the
problem OpenSim solves. OpenSim and CasADi cannot share a process: this script never
imports casadi, and only its child processes import opensim.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SETH = ROOT / "datasets" / "sources" / "seth2019"
MODELS = {0: SETH / "models" / "seth2019_TSM_subject_noWeight.osim",
          2: SETH / "models" / "seth2019_TSM_subject_2kgWeight.osim"}
ALL_TRIALS = ("ABD01", "ABD02", "ABD03", "ABD21", "ABD22", "ABD23", "FLX01", "FLX02", "FLX03",
              "FLX21", "FLX22", "FLX23", "SHRUG01", "SHRUG21")
DEFAULT_TRIALS = ("ABD01", "ABD21", "FLX01", "FLX21")
MODES = ("quasistatic", "dynamic")
#: coordinates whose generalized force is free (strong reserve): musclefit's fixed thorax and
#: the forearm and hand lumped rigidly into the humerus.
STRONG = ("ground_thorax_rot_x", "ground_thorax_rot_y", "ground_thorax_rot_z", "ground_thorax_tx",
          "ground_thorax_ty", "ground_thorax_tz", "elbow_flexion", "pro_sup")
SHOULDER = ("clav_prot", "clav_elev", "scapula_abduction", "scapula_elevation", "scapula_upward_rot",
            "scapula_winging", "plane_elv", "shoulder_elv", "axial_rot")
#: joint reactions replayed: (column prefix, joint, body the load acts on, frames it is expressed in)
REACTIONS = (("gh", "GlenoHumeral", "humerus", ("thorax", "scapula")),
             ("sc", "sternoclavicular", "clavicle", ("thorax",)),
             ("st", "scapulothoracic", "scapula", ("thorax",)))
OUT_DEFAULT = ROOT / "benchmarks" / "results" / "seth_opensim_so"
MD_DEFAULT = ROOT / "benchmarks" / "results" / "seth_opensim_so.md"


def hand_load_kg(trial: str) -> int:
    """2 for the 2 kg trials (ABD21-23, FLX21-23, SHRUG21), else 0."""
    digits = "".join(ch for ch in trial if ch.isdigit())
    return 2 if digits.startswith("2") else 0


# =========================================================================== child side
# Everything below ``_child_*`` runs in a child process that imports opensim and numpy only.
def _osim():
    if "casadi" in sys.modules:  # pragma: no cover - guards against misuse
        raise RuntimeError("opensim must not be imported next to casadi")
    import opensim as osim  # noqa: PLC0415

    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("error")
    return osim


def _names(osim_set) -> list[str]:
    return [osim_set.get(i).getName() for i in range(osim_set.getSize())]


def _read_sto(path) -> tuple[list[str], np.ndarray]:
    """Column labels and data of an OpenSim .sto/.mot table (numpy only)."""
    lines = Path(path).read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    labels = lines[end + 1].split("\t")
    data = np.array([[float(x) for x in ln.split()] for ln in lines[end + 2:] if ln.strip()])
    return [lab.strip() for lab in labels], data


def _write_table(path, kind: str, labels: list[str], times: list[str], data: np.ndarray) -> None:
    """An OpenSim table, radians/metres, the time column written from the given strings."""
    with open(path, "w") as f:
        f.write(f"{kind}\nversion=1\nnRows={len(times)}\nnColumns={len(labels) + 1}\ninDegrees=no\n"
                "endheader\n")
        f.write("\t".join(["time", *labels]) + "\n")
        for t, row in zip(times, data):
            f.write("\t".join([t, *(repr(float(v)) for v in row)]) + "\n")


def _states(osim, model, state, coords_file, speeds_file=None, lowpass_hz=-1.0):
    """The AnalyzeTool's own states storage (filter, assembly, speeds) for these files."""
    tool = osim.AnalyzeTool()
    tool.setModel(model)
    tool.setCoordinatesFileName(str(coords_file))
    if speeds_file is not None:
        tool.setSpeedsFileName(str(speeds_file))
    tool.setLowpassCutoffFrequency(lowpass_hz if lowpass_hz > 0 else -1.0)
    tool.loadStatesFromFile(state)
    return osim.Storage(tool.getStatesStorage())


def _storage_rows(store) -> tuple[np.ndarray, np.ndarray, list[str]]:
    labels = [store.getColumnLabels().get(i) for i in range(store.getColumnLabels().getSize())]
    n = store.getSize()
    times = np.empty(n)
    data = np.empty((n, len(labels) - 1))
    for k in range(n):
        v = store.getStateVector(k)
        times[k] = v.getTime()
        d = v.getData()
        data[k] = [d.get(j) for j in range(d.getSize())]
    return times, data, labels[1:]


def _child_prepare(spec: dict) -> dict:
    osim = _osim()
    work = Path(spec["work"])
    work.mkdir(parents=True, exist_ok=True)
    model = osim.Model(spec["model"])
    force_set = model.updForceSet()
    removed = []
    for i in reversed(range(force_set.getSize())):
        if force_set.get(i).getConcreteClassName() == "CoordinateActuator":
            removed.append(force_set.get(i).getName())
            force_set.remove(i)
    reserves = []
    coord_set = model.getCoordinateSet()
    for i in range(coord_set.getSize()):
        c = coord_set.get(i)
        strong = c.getName() in STRONG
        f_opt = spec["strong_reserve"] if strong else spec["shoulder_reserve"]
        if f_opt <= 0:
            continue
        act = osim.CoordinateActuator(c.getName())
        act.setName(f"{c.getName()}_reserve")
        act.setOptimalForce(float(f_opt))
        act.setMinControl(-math.inf)
        act.setMaxControl(math.inf)
        model.addForce(act)
        translational = c.getMotionType() == osim.Coordinate.Translational
        reserves.append(dict(name=act.getName(), coordinate=c.getName(), optimal_force=float(f_opt),
                             kind="strong" if strong else "weak", unit="N" if translational else "N m"))
    model.finalizeConnections()
    run_model = work / "model_run.osim"
    model.printToXML(str(run_model))

    model = osim.Model(str(run_model))
    state = model.initSystem()
    coord_set = model.getCoordinateSet()
    coords = _names(coord_set)
    t_filter = time.perf_counter()
    times, data, labels = _storage_rows(_states(osim, model, state, spec["ik"], None, spec["lowpass_hz"]))
    t_filter = time.perf_counter() - t_filter
    q = np.column_stack([data[:, labels.index(coord_set.get(c).getAbsolutePathString() + "/value")]
                         for c in coords])
    # Times on the IK file's 0.01 s grid (OpenSim resamples at its smallest step, ~1e-12 s off).
    rounded = np.round(times, 8)
    if np.any(np.diff(rounded) <= 0):
        raise RuntimeError("filtered coordinates: times do not increase after rounding")
    tstr = [f"{t:.8f}" for t in rounded]
    q_file = work / "q.mot"
    _write_table(q_file, "Coordinates", coords, tstr, q)

    # dq/dt: OpenSim's quintic GCV spline of the written coordinates (what the AnalyzeTool does).
    qd_times, qd, qd_labels = _storage_rows(osim.GCVSplineSet(5, osim.Storage(str(q_file))).constructStorage(1))
    qd = np.column_stack([qd[:, qd_labels.index(c)] for c in coords])
    # Q and U slots of every coordinate (the Ellipsoid mobilizer keeps a 4th, unused, Q slot).
    q0 = np.array([state.getQ().get(i) for i in range(state.getNQ())])
    qslot, uslot = {}, {}
    for c in coords:
        co = coord_set.get(c)
        v = co.getValue(state)
        co.setValue(state, v + 1e-3, False)
        qslot[c] = int(np.argmax(np.abs(np.array([state.getQ().get(i) for i in range(state.getNQ())]) - q0)))
        co.setValue(state, v, False)
        co.setSpeedValue(state, 1.0)
        uslot[c] = int(np.argmax(np.abs([state.getU().get(i) for i in range(state.getNU())])))
        co.setSpeedValue(state, 0.0)
    matter = model.getMatterSubsystem()
    u = np.empty_like(qd)
    n_err = 0.0
    for k in range(len(q)):
        for j, c in enumerate(coords):
            coord_set.get(c).setValue(state, float(q[k, j]), False)
        model.realizePosition(state)
        qdot = osim.Vector(state.getNQ(), 0.0)
        for j, c in enumerate(coords):
            qdot.set(qslot[c], float(qd[k, j]))
        uvec = osim.Vector(state.getNU(), 0.0)
        matter.multiplyByNInv(state, False, qdot, uvec)
        u[k] = [uvec.get(uslot[c]) for c in coords]
        back = osim.Vector(state.getNQ(), 0.0)
        matter.multiplyByN(state, False, uvec, back)
        n_err = max(n_err, max(abs(back.get(qslot[c]) - qd[k, j]) for j, c in enumerate(coords)))
    speed_labels = [coord_set.get(c).getAbsolutePathString() + "/speed" for c in coords]
    _write_table(work / "u_dynamic.sto", "Speeds", speed_labels, tstr, u)
    _write_table(work / "u_zero.sto", "Speeds", speed_labels, tstr, np.zeros_like(u))

    bodies = model.getBodySet()
    muscles = model.getMuscles()
    mus_info = []
    for i in range(muscles.getSize()):
        m = muscles.get(i)
        mil = osim.Millard2012EquilibriumMuscle.safeDownCast(m)
        mus_info.append(dict(name=m.getName(), min_control=m.getMinControl(), max_control=m.getMaxControl(),
                             max_isometric_force=m.getMaxIsometricForce(),
                             optimal_fiber_length=m.getOptimalFiberLength(),
                             tendon_slack_length=m.getTendonSlackLength(),
                             pennation_angle_at_optimal=m.getPennationAngleAtOptimalFiberLength(),
                             ignore_tendon_compliance=bool(mil.get_ignore_tendon_compliance()) if mil else None))
    gravity = model.getGravity()
    return dict(
        opensim_version=osim.GetVersionAndDate(), model=str(spec["model"]), run_model=str(run_model),
        removed_actuators=removed[::-1], reserves=reserves, coordinates=coords,
        speed_labels=speed_labels, q_file=str(q_file), u_dynamic=str(work / "u_dynamic.sto"),
        u_zero=str(work / "u_zero.sto"), n_rows=len(tstr), first_time=tstr[0], last_time=tstr[-1],
        filter_and_assembly_s=round(t_filter, 3), nq=state.getNQ(), nu=state.getNU(),
        N_roundtrip_max_abs=n_err,
        u_minus_qdot_max_abs={c: float(np.max(np.abs(u[:, j] - qd[:, j]))) for j, c in enumerate(coords)},
        qdot_max_abs={c: float(np.max(np.abs(qd[:, j]))) for j, c in enumerate(coords)},
        body_mass_kg={b: bodies.get(b).getMass() for b in _names(bodies)},
        hand_mass_center=[bodies.get("hand").getMassCenter().get(i) for i in range(3)],
        gravity=[gravity.get(i) for i in range(3)],
        constraints={c: bool(model.getConstraintSet().get(c).get_isEnforced())
                     for c in _names(model.getConstraintSet())},
        muscles=mus_info,
    )


def _child_replay(spec: dict) -> dict:
    """Replay the optimised forces frame by frame; arrays to ``spec['out']`` (.npz)."""
    osim = _osim()
    model = osim.Model(spec["run_model"])
    state = model.initSystem()
    ac = model.getConstraintSet().get("AC")
    rl = ac.getRecordLabels()
    ac_labels = [rl.get(i) for i in range(rl.getSize())]
    # The states exactly as the AnalyzeTool of the SO run forms them, and the target accelerations
    # as StaticOptimization forms them: GCVSplineSet(5, states).constructStorage(1).
    st = _states(osim, model, state, spec["q_file"], spec["u_file"])
    times, data, labels = _storage_rows(st)
    d_times, d_data, d_labels = _storage_rows(osim.GCVSplineSet(5, st).constructStorage(1))
    model_states = [model.getStateVariableNames().get(i) for i in range(model.getNumStateVariables())]
    to_model = [model_states.index(lab) for lab in labels]
    coord_set = model.getCoordinateSet()
    coords = _names(coord_set)
    speed_cols = [d_labels.index(coord_set.get(c).getAbsolutePathString() + "/speed") for c in coords]

    f_labels, f_data = _read_sto(spec["forces"])
    a_labels, a_data = _read_sto(spec["activations"])
    actuators = model.getActuators()
    act_names = _names(actuators)
    scalar = [osim.ScalarActuator.safeDownCast(actuators.get(i)) for i in range(actuators.getSize())]
    for act in scalar:
        act.overrideActuation(state, True)
    muscles = model.getMuscles()
    mus_names = _names(muscles)
    mus = [muscles.get(i) for i in range(muscles.getSize())]
    ground = model.getGround()
    bodies = model.getBodySet()
    frames = {name: bodies.get(name) for name in ("thorax", "scapula")}
    joints = {jn: model.getJointSet().get(jn) for _, jn, _, _ in REACTIONS}

    def vec(v) -> list[float]:
        return [v.get(0), v.get(1), v.get(2)]

    n = f_data.shape[0]
    out = {key: np.full((n, len(coords)), np.nan) for key in ("q", "u", "udot_target", "udot_actual")}
    out.update(capacity=np.full((n, len(mus)), np.nan), mt_length=np.full((n, len(mus)), np.nan),
               mt_speed=np.full((n, len(mus)), np.nan), ac_record=np.full((n, len(ac_labels)), np.nan))
    for prefix, _, _, in_frames in REACTIONS:
        for fr in in_frames:
            out[f"{prefix}_force_{fr}"] = np.full((n, 3), np.nan)
            out[f"{prefix}_moment_{fr}"] = np.full((n, 3), np.nan)
    vals = model.getStateVariableValues(state)
    t0 = time.perf_counter()
    for i in range(n):
        t = f_data[i, 0]
        k = int(np.argmin(np.abs(times - t)))
        if abs(times[k] - t) > 1e-6 * max(1.0, abs(t)):
            raise RuntimeError(f"no state at time {t}")
        for j, m in enumerate(to_model):
            vals.set(m, float(data[k, j]))
        model.setStateVariableValues(state, vals)
        model.assemble(state)
        model.realizeVelocity(state)
        for j, c in enumerate(coords):
            co = coord_set.get(c)
            out["q"][i, j] = co.getValue(state)
            out["u"][i, j] = co.getSpeedValue(state)
        out["udot_target"][i] = d_data[k, speed_cols]
        for j, m in enumerate(mus):
            out["capacity"][i, j] = m.calcInextensibleTendonActiveFiberForce(state, 1.0)
            out["mt_length"][i, j] = m.getLength(state)
            out["mt_speed"][i, j] = m.getLengtheningSpeed(state)
        for j, act in enumerate(scalar):
            act.setOverrideActuation(state, float(f_data[i, f_labels.index(act_names[j])]))
        model.realizeAcceleration(state)
        for j, c in enumerate(coords):
            out["udot_actual"][i, j] = coord_set.get(c).getAccelerationValue(state)
        for prefix, jn, _, in_frames in REACTIONS:
            sv = joints[jn].calcReactionOnChildExpressedInGround(state)
            for fr in in_frames:
                out[f"{prefix}_force_{fr}"][i] = vec(ground.expressVectorInAnotherFrame(state, sv.get(1), frames[fr]))
                out[f"{prefix}_moment_{fr}"][i] = vec(ground.expressVectorInAnotherFrame(state, sv.get(0), frames[fr]))
        rec = ac.getRecordValues(state)
        out["ac_record"][i] = [rec.get(j) for j in range(rec.getSize())]
    replay_s = time.perf_counter() - t0
    np.savez_compressed(spec["out"], time=f_data[:, 0], coords=np.array(coords), muscles=np.array(mus_names),
                        ac_labels=np.array(ac_labels),
                        activation=np.column_stack([a_data[:, a_labels.index(m)] for m in mus_names]),
                        muscle_force=np.column_stack([f_data[:, f_labels.index(m)] for m in mus_names]), **out)
    return dict(out=spec["out"], frames=int(n), replay_s=round(replay_s, 3))


def _child_main(argv: list[str]) -> int:
    kind, spec_path = argv[0], argv[1]
    spec = json.loads(Path(spec_path).read_text())
    result = {"prepare": _child_prepare, "replay": _child_replay}[kind](spec)
    sys.stdout.flush()
    print(json.dumps(result), flush=True)
    return 0


# ========================================================================== parent side
def _child_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["MUSCLEFIT_BACKGROUND_COMPILE"] = "0"
    return env


def run_child(kind: str, spec: dict, work: Path) -> dict:
    spec_path = work / f"{kind}_{spec.get('tag', 'spec')}.json"
    spec_path.write_text(json.dumps(spec, indent=1))
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", kind, str(spec_path)],
                          capture_output=True, text=True, env=_child_env(), cwd=str(work))
    if proc.returncode != 0:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-15:])
        raise RuntimeError(f"child '{kind}' failed (exit {proc.returncode}):\n{tail}")
    return json.loads([ln for ln in proc.stdout.splitlines() if ln.startswith("{")][-1])


def _ipopt_messages(log_path) -> list[str]:
    """The Ipopt failure lines of an OpenSim log."""
    try:
        text = Path(log_path).read_text()
    except OSError:
        return []
    return [ln.strip() for ln in text.splitlines() if "Optimizer failed" in ln]


def _log(msg: str) -> None:
    print(msg, flush=True)


def _fmt(x, digits=7) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "nan"
    return f"{x:.{digits}g}"


def so_run(args_list: list[str]) -> tuple[dict, float]:
    from musclefit.crosscheck import run_opensim_command  # noqa: PLC0415 - numpy-only module

    t = time.perf_counter()
    s = run_opensim_command(args_list)
    return s, time.perf_counter() - t


def build_rows(trial: str, mode: str, rep: dict, so: dict, prep: dict) -> tuple[list[str], list[list[str]]]:
    """CSV columns and rows of one mode of one trial."""
    f_labels, f_data = _read_sto(so["forces_table"])
    failed = {round(t, 6) for t in so["failed_frame_times"]}
    perf = dict(zip([round(t, 6) for t in so["frame_times"]], so["performance"]))
    viol = dict(zip([round(t, 6) for t in so["frame_times"]], so["constraint_violation"]))
    ik_labels, ik = _read_sto(SETH / "ik" / f"{trial}.mot")
    ik_t = ik[:, 0]
    coords, muscles = list(rep["coords"]), list(rep["muscles"])
    reserves = [r for r in prep["reserves"]]
    cols = ["mode", "frame", "time", "solved", "objective_all", "objective_muscles", "accel_residual_norm",
            "accel_residual_max_abs"]
    cols += [f"force.{m}" for m in muscles] + [f"activation.{m}" for m in muscles]
    cols += [f"capacity.{m}" for m in muscles]
    cols += [f"reserve.{r['coordinate']}" for r in reserves]
    for prefix, _, body, in_frames in REACTIONS:
        for fr in in_frames:
            cols += [f"{prefix}.force_on_{body}.in_{fr}.{a}" for a in "xyz"]
        cols += [f"{prefix}.moment_on_{body}.in_{in_frames[0]}.{a}" for a in "xyz"]
    cols += ["gh.magnitude"]
    cols += [f"ac.force_on_scapula.in_thorax.{a}" for a in "xyz"]
    cols += [f"q.{c}" for c in coords] + [f"u.{c}" for c in coords] + [f"udot.{c}" for c in coords]
    rows = []
    t = rep["time"]
    obj_m = np.sum(rep["activation"] ** 2, axis=1)
    res = rep["udot_target"] - rep["udot_actual"]
    ac_force = ac_on_scapula(rep)
    for i in range(len(t)):
        key = round(float(t[i]), 6)
        frame = int(np.argmin(np.abs(ik_t - t[i])))
        row = [mode, str(frame), f"{ik_t[frame]:.6f}", "0" if key in failed else "1", _fmt(perf.get(key)),
               _fmt(obj_m[i]), _fmt(viol.get(key)), _fmt(float(np.max(np.abs(res[i]))))]
        row += [_fmt(v) for v in rep["muscle_force"][i]] + [_fmt(v) for v in rep["activation"][i]]
        row += [_fmt(v) for v in rep["capacity"][i]]
        row += [_fmt(f_data[i, f_labels.index(r["name"])]) for r in reserves]
        for prefix, _, _, in_frames in REACTIONS:
            for fr in in_frames:
                row += [_fmt(v) for v in rep[f"{prefix}_force_{fr}"][i]]
            row += [_fmt(v) for v in rep[f"{prefix}_moment_{in_frames[0]}"][i]]
        row += [_fmt(float(np.linalg.norm(rep["gh_force_thorax"][i])))]
        row += [_fmt(v) for v in ac_force[i]]
        row += [_fmt(v, 10) for v in rep["q"][i]] + [_fmt(v, 10) for v in rep["u"][i]]
        row += [_fmt(v, 10) for v in rep["udot_target"][i]]
        rows.append(row)
    return cols, rows


def ac_on_scapula(rep: dict) -> np.ndarray:
    """AC force applied on the scapula by the clavicle, thorax frame.

    OpenSim's ``Constraint.getRecordValues`` gives, per constrained body, Simbody's constraint
    force (force first, then moment) in the constraint's ancestor body frame (the thorax,
    common parent of clavicle and scapula) with the sign *opposite* to an applied force.
    """
    labels = list(rep["ac_labels"])
    k = labels.index("AC_scapula_Fx")
    return -rep["ac_record"][:, k:k + 3]


def tight_stats(tight: dict, tight_so: dict, base: dict, base_so: dict) -> dict:
    """Default-tolerance quasi-static solution against the tight-tolerance one, same frames.

    Used: frames the default run solved and where the tight solution meets the acceleration
    constraints (largest residual below 1e-3; at a tight tolerance Ipopt often ends with
    "Restoration failed" and its last iterate is then sometimes far off).
    """
    idx = np.array([int(np.argmin(np.abs(base["time"] - tt))) for tt in tight["time"]])
    ok_t = np.max(np.abs(tight["udot_target"] - tight["udot_actual"]), axis=1) < 1e-3
    use = ok_t & solved_mask(base, base_so)[idx]
    out = dict(frames=int(len(idx)), failed_frames=tight_so["n_failed_frames"],
               frames_meeting_constraints=int(ok_t.sum()), frames_used=int(use.sum()),
               steady_time_per_frame_s=tight_so["time_per_frame_steady_s"],
               failure_messages=sorted(set(_ipopt_messages(tight_so["log"]))))
    if not use.any():
        return out
    bi = idx[use]
    obj_t = np.sum(tight["activation"][use] ** 2, axis=1)
    obj_b = np.sum(base["activation"][bi] ** 2, axis=1)
    gh_t = np.linalg.norm(tight["gh_force_thorax"][use], axis=1)
    gh_b = np.linalg.norm(base["gh_force_thorax"][bi], axis=1)
    a_t, a_b = tight["activation"][use], base["activation"][bi]
    out.update(
        objective_muscles_default_minus_tight_mean=float(np.mean(obj_b - obj_t)),
        objective_muscles_relative_gap_mean=float(np.mean((obj_b - obj_t) / obj_t)),
        objective_muscles_relative_gap_max=float(np.max((obj_b - obj_t) / obj_t)),
        activation_max_abs_diff=float(np.max(np.abs(a_b - a_t))),
        muscle_force_max_abs_diff_N=float(np.max(np.abs(base["muscle_force"][bi] - tight["muscle_force"][use]))),
        gh_magnitude_max_abs_diff_N=float(np.max(np.abs(gh_b - gh_t))),
        gh_vector_max_abs_diff_N=float(np.max(np.abs(base["gh_force_thorax"][bi] - tight["gh_force_thorax"][use]))),
        share_activations_below_0p0105=dict(default=float(np.mean(a_b < 0.0105)), tight=float(np.mean(a_t < 0.0105))),
        max_accel_residual=float(np.max(np.abs(tight["udot_target"] - tight["udot_actual"])[use])))
    return out


def solved_mask(rep: dict, so: dict) -> np.ndarray:
    """False at the frames where OpenSim's optimizer reported a failure."""
    failed = {round(t, 6) for t in so["failed_frame_times"]}
    return np.array([round(float(t), 6) not in failed for t in rep["time"]])


def load_npz(path) -> dict:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def run_trial(trial: str, a, work_root: Path, out_dir: Path) -> dict:
    load = hand_load_kg(trial)
    model = MODELS[load]
    ik = SETH / "ik" / f"{trial}.mot"
    work = work_root / trial
    work.mkdir(parents=True, exist_ok=True)
    t_trial = time.perf_counter()
    prep = run_child("prepare", dict(tag=trial, model=str(model), ik=str(ik), work=str(work),
                                     lowpass_hz=a.lowpass, strong_reserve=a.strong_reserve,
                                     shoulder_reserve=a.shoulder_reserve), work)
    _log(f"{trial}: model {model.name}, {prep['n_rows']} filtered+assembled rows "
         f"({prep['filter_and_assembly_s']:.1f} s)")
    _, ik_data = _read_sto(ik)
    n_ik = ik_data.shape[0]
    first = a.first_frame
    if not 0 <= first < n_ik:
        raise SystemExit(f"seth_opensim_so: --first-frame {first} is outside the {n_ik} rows of {ik.name}.")
    n = n_ik - first if a.frames is None else min(a.frames, n_ik - first)
    t0, t1 = float(ik_data[first, 0]), float(ik_data[first + n - 1, 0])
    result = dict(trial=trial, hand_load_kg=load, model=str(model.relative_to(ROOT)), ik=str(ik.relative_to(ROOT)),
                  ik_rows=int(n_ik), first_frame=first, frames=int(n), t0=t0, t1=t1, prepare=prep, modes={})
    for mode in a.modes:
        u_file = prep["u_zero"] if mode == "quasistatic" else prep["u_dynamic"]
        mdir = work / mode
        so, wall = so_run(["static-opt", "--model", prep["run_model"], "--ik", prep["q_file"], "--speeds", u_file,
                           "--lowpass", "0", "--t0", repr(t0), "--t1", repr(t1), "--reserves", "model",
                           "--out-dir", str(mdir), "--name", f"{trial}_{mode}", "--joint-reaction",
                           "GlenoHumeral", "--jr-on", "child", "--jr-frame", "parent"])
        t_rep = time.perf_counter()
        rep_info = run_child("replay", dict(tag=f"{trial}_{mode}", run_model=prep["run_model"],
                                            q_file=prep["q_file"], u_file=u_file, forces=so["forces_table"],
                                            activations=so["activations_table"],
                                            out=str(mdir / f"{trial}_{mode}_replay.npz")), work)
        rep = load_npz(rep_info["out"])
        rep_wall = time.perf_counter() - t_rep
        jr = so["joint_reaction"] or {}
        jr_force = np.asarray(jr.get("force_N", []), float)
        gh_s = rep["gh_force_scapula"]
        jr_diff = float(np.max(np.abs(jr_force - gh_s))) if jr_force.shape == gh_s.shape else None
        result["modes"][mode] = dict(so=so, so_call_wall_s=round(wall, 3), replay=rep_info,
                                     replay_call_wall_s=round(rep_wall, 3),
                                     jointreaction_vs_replay_max_abs_N=jr_diff)
        shoulder = [r for r in prep["reserves"] if r["coordinate"] in SHOULDER]
        f_labels, f_data = _read_sto(so["forces_table"])
        smax = max((float(np.max(np.abs(f_data[:, f_labels.index(r["name"])]))) for r in shoulder), default=None)
        _log(f"{trial} {mode}: {so['n_frames']} frames, {so['n_failed_frames']} failed, "
             f"{so['time_per_frame_steady_s'] * 1e3:.1f} ms/frame steady, SO wall {so['wall_time_s']:.1f} s, "
             f"peak |GH| {np.nanmax(np.linalg.norm(rep['gh_force_thorax'], axis=1)):.1f} N, "
             f"max shoulder reserve {smax if smax is not None else float('nan'):.3g} N m")
    if a.tight_frames > 0 and "quasistatic" in result["modes"]:
        # The same quasi-static problem solved to Ipopt tolerance 1e-8: how far from the optimum
        # OpenSim's default tolerance (1e-4) stops.
        nt = min(a.tight_frames, n)
        ft = first + (n - nt) // 2
        so, wall = so_run(["static-opt", "--model", prep["run_model"], "--ik", prep["q_file"], "--speeds",
                           prep["u_zero"], "--lowpass", "0", "--t0", repr(float(ik_data[ft, 0])), "--t1",
                           repr(float(ik_data[ft + nt - 1, 0])), "--reserves", "model", "--convergence",
                           repr(a.tight_tolerance), "--max-iterations", "1000", "--out-dir",
                           str(work / "quasistatic_tight"), "--name", f"{trial}_quasistatic_tight",
                           "--joint-reaction", "none"])
        rep_info = run_child("replay", dict(tag=f"{trial}_tight", run_model=prep["run_model"], q_file=prep["q_file"],
                                            u_file=prep["u_zero"], forces=so["forces_table"],
                                            activations=so["activations_table"],
                                            out=str(work / "quasistatic_tight" / f"{trial}_tight_replay.npz")), work)
        tight = load_npz(rep_info["out"])
        base = load_npz(result["modes"]["quasistatic"]["replay"]["out"])
        result["quasistatic_tight"] = dict(
            so=so, so_call_wall_s=round(wall, 3), tolerance=a.tight_tolerance, max_iterations=1000,
            first_frame=int(ft), replay=rep_info,
            **tight_stats(tight, so, base, result["modes"]["quasistatic"]["so"]))
        q = result["quasistatic_tight"]
        if q.get("frames_used"):
            _log(f"{trial} quasistatic at tolerance {a.tight_tolerance:g} ({nt} frames from row {ft}, "
                 f"{so['n_failed_frames']} flagged failed, {q['frames_used']} used): default tolerance objective "
                 f"+{100 * q['objective_muscles_relative_gap_mean']:.2f}% "
                 f"(max +{100 * q['objective_muscles_relative_gap_max']:.2f}%), "
                 f"|da| <= {q['activation_max_abs_diff']:.4f}, |dF| <= {q['muscle_force_max_abs_diff_N']:.2f} N, "
                 f"||GH|| differs <= {q['gh_magnitude_max_abs_diff_N']:.2f} N; "
                 f"{so['time_per_frame_steady_s']:.2f} s/frame")
    if a.default_frames > 0:
        nd = min(a.default_frames, n_ik)
        fd = max(0, (n_ik - nd) // 2)
        so, wall = so_run(["static-opt", "--model", prep["run_model"], "--ik", str(ik), "--lowpass",
                           repr(a.lowpass), "--frames", str(nd), "--first-frame", str(fd), "--reserves", "model",
                           "--out-dir", str(work / "opensim_default"), "--name", f"{trial}_opensim_default",
                           "--joint-reaction", "none"])
        result["opensim_default"] = dict(so=so, so_call_wall_s=round(wall, 3))
        _log(f"{trial} opensim_default (IK file, {a.lowpass:g} Hz, u = dq/dt): {so['n_frames']} frames from "
             f"row {fd}, {so['n_failed_frames']} failed, median acceleration residual "
             f"{np.median(so['constraint_violation']):.3g} rad/s^2, "
             f"{so['time_per_frame_steady_s'] * 1e3:.0f} ms/frame")
    result["trial_wall_s"] = round(time.perf_counter() - t_trial, 2)
    (work / "run.json").write_text(json.dumps(result, indent=1) + "\n")  # for --render-only
    return result


# --------------------------------------------------------------------------- outputs
def trial_summary(res: dict) -> dict:
    out = {}
    for mode, m in res["modes"].items():
        so = m["so"]
        rep = load_npz(m["replay"]["out"])
        solved = solved_mask(rep, so)
        gh_all = np.linalg.norm(rep["gh_force_thorax"], axis=1)
        gh = np.where(solved, gh_all, np.nan)
        f_labels, f_data = _read_sto(so["forces_table"])  # full precision (the summary rounds to 1e-6)
        peak = {r["name"]: float(np.max(np.abs(f_data[solved, f_labels.index(r["name"])])))
                for r in res["prepare"]["reserves"]}
        peak_all = {r["name"]: float(np.max(np.abs(f_data[:, f_labels.index(r["name"])])))
                    for r in res["prepare"]["reserves"] if r["coordinate"] in SHOULDER}
        shoulder = {r["name"]: peak[r["name"]] for r in res["prepare"]["reserves"] if r["coordinate"] in SHOULDER}
        strong = {r["name"]: peak[r["name"]] for r in res["prepare"]["reserves"] if r["coordinate"] in STRONG}
        worst = max(shoulder, key=lambda k: shoulder[k]) if shoulder else None
        res_acc = np.max(np.abs(rep["udot_target"] - rep["udot_actual"]), axis=1)
        ac = np.linalg.norm(ac_on_scapula(rep), axis=1)
        out[mode] = dict(
            frames=so["n_frames"], failed_frames=so["n_failed_frames"],
            failed_frame_times=so["failed_frame_times"],
            steady_time_per_frame_s=so["time_per_frame_steady_s"], first_frame_s=so["first_frame_s"],
            so_wall_s=so["wall_time_s"], so_setup_s=so["setup_time_s"],
            jointreaction_wall_s=(so["joint_reaction"] or {}).get("wall_time_s"),
            so_call_wall_s=m["so_call_wall_s"], replay_call_wall_s=m["replay_call_wall_s"],
            peak_gh_N=float(np.nanmax(gh)), mean_gh_N=float(np.nanmean(gh)),
            peak_gh_frame=int(np.nanargmax(gh)) + res["first_frame"],
            peak_gh_all_frames_N=float(np.max(gh_all)),
            peak_ac_N=float(np.max(ac[solved])),
            peak_sc_N=float(np.max(np.linalg.norm(rep["sc_force_thorax"], axis=1)[solved])),
            max_gh_moment_Nm=float(np.max(np.linalg.norm(rep["gh_moment_thorax"], axis=1)[solved])),
            max_shoulder_reserve=shoulder[worst] if worst else None, max_shoulder_reserve_name=worst,
            max_abs_reserve_shoulder=shoulder, max_abs_reserve_strong=strong,
            max_abs_reserve_shoulder_all_frames=peak_all,
            max_accel_residual=float(np.max(res_acc[solved])), median_accel_residual=float(np.median(res_acc)),
            max_accel_residual_all_frames=float(np.max(res_acc)),
            max_log_constraint_violation=float(np.max(so["constraint_violation"])),
            objective_muscles_mean=float(np.mean(np.sum(rep["activation"][solved] ** 2, axis=1))),
            min_activation=float(np.min(rep["activation"][solved])),
            max_activation=float(np.max(rep["activation"][solved])),
            note="peaks, means, ranges and reserves over the solved frames unless named *_all_frames",
            jointreaction_vs_replay_max_abs_N=m["jointreaction_vs_replay_max_abs_N"],
            force_equals_activation_times_capacity_max_abs_N=float(
                np.max(np.abs(rep["muscle_force"] - rep["activation"] * rep["capacity"]))),
        )
    if "quasistatic" in res["modes"] and "dynamic" in res["modes"]:
        r = {m: load_npz(res["modes"][m]["replay"]["out"]) for m in ("quasistatic", "dynamic")}
        both = solved_mask(r["quasistatic"], res["modes"]["quasistatic"]["so"]) & solved_mask(
            r["dynamic"], res["modes"]["dynamic"]["so"])
        d = (np.linalg.norm(r["dynamic"]["gh_force_thorax"], axis=1)
             - np.linalg.norm(r["quasistatic"]["gh_force_thorax"], axis=1))[both]
        out["gh_dynamic_minus_quasistatic_N"] = dict(
            frames=int(both.sum()), median_abs=float(np.median(np.abs(d))), p95_abs=float(np.percentile(np.abs(d), 95)),
            max_increase=float(np.max(d)), max_decrease=float(-np.min(d)))
    q = res.get("quasistatic_tight")
    if q:
        tight_npz = Path(q["so"]["out_dir"]) / f"{res['trial']}_tight_replay.npz"
        stats = tight_stats(load_npz(tight_npz), q["so"], load_npz(res["modes"]["quasistatic"]["replay"]["out"]),
                            res["modes"]["quasistatic"]["so"])
        out["quasistatic_tight"] = dict(tolerance=q["tolerance"], max_iterations=q["max_iterations"],
                                        first_frame=q["first_frame"], so_call_wall_s=q["so_call_wall_s"], **stats)
    d = res.get("opensim_default")
    if d:
        so = d["so"]
        out["opensim_default"] = dict(frames=so["n_frames"], failed_frames=so["n_failed_frames"],
                                      first_time=so["t0"], last_time=so["t1"],
                                      median_constraint_violation=float(np.median(so["constraint_violation"])),
                                      steady_time_per_frame_s=so["time_per_frame_steady_s"])
    return out


def write_trial(res: dict, out_dir: Path, a, machine: dict) -> dict:
    trial = res["trial"]
    cols, rows = None, []
    for mode in a.modes:
        m = res["modes"][mode]
        cols, mode_rows = build_rows(trial, mode, load_npz(m["replay"]["out"]), m["so"], res["prepare"])
        rows += mode_rows
    import gzip

    # gzip with a fixed mtime: the same results give the same bytes (a fifth of the text)
    with open(out_dir / f"{trial}.csv.gz", "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as gz:
        gz.write((",".join(cols) + "\n").encode())
        for r in rows:
            gz.write((",".join(r) + "\n").encode())
    summ = trial_summary(res)
    prep = res["prepare"]
    muscles = prep["muscles"]
    info = dict(
        trial=trial, hand_load_kg=res["hand_load_kg"], opensim_version=prep["opensim_version"],
        model=res["model"], ik=res["ik"], ik_rows=res["ik_rows"], first_frame=res["first_frame"],
        frames=res["frames"], t0=res["t0"], t1=res["t1"],
        hand_mass_kg=prep["body_mass_kg"]["hand"], body_mass_kg=prep["body_mass_kg"],
        hand_mass_center_in_hand=prep["hand_mass_center"], gravity=prep["gravity"],
        constraints_enforced=prep["constraints"],
        settings=dict(
            tool="AnalyzeTool + StaticOptimization, then AnalyzeTool + JointReaction (forces_file = SO forces)",
            command="python -m musclefit.crosscheck.opensim_ref static-opt --reserves model --lowpass 0 "
                    "--speeds <u file> --joint-reaction GlenoHumeral --jr-on child --jr-frame parent",
            activation_exponent=2.0, use_muscle_physiology=True, optimizer="Ipopt (SimTK InteriorPoint)",
            optimizer_convergence_criterion=1e-4, optimizer_max_iterations=100,
            coordinate_filter=(f"OpenSim AnalyzeTool: pad by half the trial, Storage.lowpassIIR({a.lowpass:g} Hz): "
                               "3rd-order Butterworth, forwards and backwards"),
            lowpass_hz=a.lowpass, assembly="Model.assemble per frame, AC PointConstraint enforced",
            speeds={"quasistatic": "0 (file u_zero.sto): target accelerations 0",
                    "dynamic": "u = N(q)^-1 dq/dt, dq/dt from OpenSim's quintic GCV spline; target udot = "
                               "d/dt of OpenSim's quintic GCV spline of u"},
            strong_reserve_optimal_force=a.strong_reserve, shoulder_reserve_optimal_force=a.shoulder_reserve,
            removed_model_actuators=prep["removed_actuators"]),
        reserves=prep["reserves"],
        activation_bounds={mm["name"]: [mm["min_control"], mm["max_control"]] for mm in muscles},
        muscles=muscles,
        speeds_check=dict(u_minus_qdot_max_abs=prep["u_minus_qdot_max_abs"], qdot_max_abs=prep["qdot_max_abs"],
                          N_roundtrip_max_abs=prep["N_roundtrip_max_abs"]),
        summary=summ,
        timing=dict(trial_wall_s=res["trial_wall_s"], prepare_filter_and_assembly_s=prep["filter_and_assembly_s"],
                    note="steady_time_per_frame_s: median of the gaps between OpenSim's per-frame log time "
                         "stamps over all frames but the first (the SO solve of one frame, no set-up); "
                         "so_wall_s: AnalyzeTool.run() of the SO; so_call_wall_s: the whole static-opt child "
                         "process (start-up, model load, filter, SO, JointReaction)."),
        opensim_so_summaries={mode: {k: v for k, v in res["modes"][mode]["so"].items()
                                     if k not in ("frame_times", "frame_wall_s", "performance",
                                                  "constraint_violation", "muscle_force_sum_N", "joint_reaction")}
                              for mode in a.modes},
        opensim_default=res.get("opensim_default", {}).get("so") and {
            k: v for k, v in res["opensim_default"]["so"].items() if k not in ("muscle_force_sum_N",)},
        csv_columns=cols,
        machine=machine,
    )
    (out_dir / f"{trial}.json").write_text(json.dumps(info, indent=1) + "\n")
    return info


def render_md(infos: list[dict], a, machine: dict) -> str:
    lines = ["# OpenSim 4.6 StaticOptimization on the Seth 2019 model (musclefit's problem)", "",
             f"Run {machine['date']} on {machine['cpu']} ({machine['cpus_available']} cores available, load "
             f"{machine['load_average_at_start']}), OpenSim {infos[0]['opensim_version'] if infos else '?'}. "
             "Made by `python benchmarks/seth_opensim_so.py`; the problem solved and the column meanings are in "
             "`seth_opensim_so/README.md`, the per-frame results in `seth_opensim_so/<TRIAL>.csv.gz`, what was run "
             "in `seth_opensim_so/<TRIAL>.json`.", "",
             f"Configuration: AC constraint enforced; coordinates filtered at {a.lowpass:g} Hz (OpenSim's "
             "AnalyzeTool filter) and assembled; strong reserves (optimal force "
             f"{a.strong_reserve:g}) on the 6 ground_thorax coordinates, elbow_flexion and pro_sup; "
             + (f"weak reserves (optimal force {a.shoulder_reserve:g} N m) on the 9 shoulder coordinates"
                if a.shoulder_reserve > 0 else "no reserves on the 9 shoulder coordinates")
             + "; activation exponent 2, muscle physiology on, min activation 0.01.", "",
             "| trial | load | mode | frames | failed | steady ms/frame | SO wall s | peak GH N (frame) | mean GH N "
             "| peak AC N | max shoulder reserve N m (coordinate) | max accel residual rad/s^2 |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for info in infos:
        for mode in a.modes:
            s = info["summary"][mode]
            lines.append(
                f"| {info['trial']} | {info['hand_load_kg']} kg | {mode} | {s['frames']} | {s['failed_frames']} | "
                f"{s['steady_time_per_frame_s'] * 1e3:.1f} | {s['so_wall_s']:.1f} | {s['peak_gh_N']:.1f} "
                f"({s['peak_gh_frame']}) | {s['mean_gh_N']:.1f} | {s['peak_ac_N']:.1f} | "
                f"{_fmt(s['max_shoulder_reserve'], 3)} "
                f"({(s['max_shoulder_reserve_name'] or '-').replace('_reserve', '')}) | "
                f"{s['max_accel_residual']:.2g} |")
    lines += ["", "Peak and mean GH force, peak AC force and largest acceleration residual are over the frames "
              "OpenSim solved (a failed frame keeps Ipopt's last iterate, often meaningless: see "
              "`peak_gh_all_frames_N` in the JSON; the CSV flags it `solved = 0`)."]
    if any("gh_dynamic_minus_quasistatic_N" in i["summary"] for i in infos):
        lines += ["", "Effect of the real accelerations: |GH| dynamic minus quasi-static, frames solved in both:", "",
                  "| trial | frames | median abs N | 95th pct abs N | max increase N | max decrease N |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for info in infos:
            g = info["summary"].get("gh_dynamic_minus_quasistatic_N")
            if g:
                lines.append(f"| {info['trial']} | {g['frames']} | {g['median_abs']:.1f} | {g['p95_abs']:.1f} | "
                             f"{g['max_increase']:.1f} | {g['max_decrease']:.1f} |")
    if any("opensim_default" in i["summary"] for i in infos):
        lines += ["", "OpenSim's default pipeline on the same model and reserves (IK file, AnalyzeTool filter, "
                  "speeds u = dq/dt, AC enforced), on a stretch in the middle of each trial:", "",
                  "| trial | frames | failed | median acceleration-constraint violation rad/s^2 | steady ms/frame |",
                  "| --- | --- | --- | --- | --- |"]
        for info in infos:
            d = info["summary"].get("opensim_default")
            if d:
                lines.append(f"| {info['trial']} | {d['frames']} | {d['failed_frames']} | "
                             f"{d['median_constraint_violation']:.3g} | {d['steady_time_per_frame_s'] * 1e3:.0f} |")
    if any("quasistatic_tight" in i["summary"] for i in infos):
        lines += ["", "How close OpenSim's default Ipopt tolerance (optimizer_convergence_criterion 1e-4) gets to "
                  "the optimum: the quasi-static problem re-solved on a stretch mid-trial at a tight tolerance "
                  "(max 1000 iterations); 'flagged failed' are frames where Ipopt stopped with an error at that "
                  "tolerance (\"Restoration failed\"); 'used' are the frames where the tight solution still meets "
                  "the acceleration constraints (largest residual < 1e-3) and the default run solved:", "",
                  "| trial | frames | tolerance | flagged failed | used | objective excess of the default, mean (max) "
                  "| max abs activation diff | max abs muscle force diff N | max abs GH magnitude diff N "
                  "| share of activations < 0.0105, default / tight | s/frame |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for info in infos:
            q = info["summary"].get("quasistatic_tight")
            if q and q.get("frames_used"):
                lines.append(f"| {info['trial']} | {q['frames']} | {q['tolerance']:g} | {q['failed_frames']} | "
                             f"{q['frames_used']} | "
                             f"{100 * q['objective_muscles_relative_gap_mean']:.2f}% "
                             f"({100 * q['objective_muscles_relative_gap_max']:.2f}%) | "
                             f"{q['activation_max_abs_diff']:.4f} | {q['muscle_force_max_abs_diff_N']:.2f} | "
                             f"{q['gh_magnitude_max_abs_diff_N']:.2f} | "
                             f"{q['share_activations_below_0p0105']['default']:.2f} / "
                             f"{q['share_activations_below_0p0105']['tight']:.2f} | "
                             f"{q['steady_time_per_frame_s']:.2f} |")
    lines += ["", "Checks per trial and mode (all in the JSON): JointReaction's GH force against the replay "
              "(largest difference), muscle force against activation x capacity, the muscle-only objective, "
              "the activation range.", "",
              "| trial | mode | JointReaction vs replay N | F - a x capacity N | mean sum a^2 (muscles) "
              "| activation range | max GH moment N m | SO+JR process s | replay s |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for info in infos:
        for mode in a.modes:
            s = info["summary"][mode]
            lines.append(f"| {info['trial']} | {mode} | {_fmt(s['jointreaction_vs_replay_max_abs_N'], 2)} | "
                         f"{s['force_equals_activation_times_capacity_max_abs_N']:.2g} | "
                         f"{s['objective_muscles_mean']:.4f} | {s['min_activation']:.3f} - {s['max_activation']:.3f} | "
                         f"{s['max_gh_moment_Nm']:.2g} | {s['so_call_wall_s']:.0f} | {s['replay_call_wall_s']:.0f} |")
    return "\n".join(lines) + "\n"


def machine_info() -> dict:
    import importlib.metadata as md  # noqa: PLC0415

    def version(p):
        try:
            return md.version(p)
        except md.PackageNotFoundError:
            return None
    cpu = platform.processor() or platform.machine()
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                cpu = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        avail = len(os.sched_getaffinity(0))
    except AttributeError:
        avail = os.cpu_count()
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return dict(date=time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()), cpu=cpu, logical_cpus=os.cpu_count(),
                cpus_available=avail, load_average_at_start=load, os=platform.platform(),
                python=sys.version.split()[0], packages={p: version(p) for p in ("numpy", "opensim", "musclefit")})


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        return _child_main(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", nargs="+", default=list(DEFAULT_TRIALS), choices=ALL_TRIALS, metavar="TRIAL",
                    help=f"trials (default {' '.join(DEFAULT_TRIALS)}; any of {' '.join(ALL_TRIALS)})")
    ap.add_argument("--frames", type=int, default=None, help="frames per trial from --first-frame (default: all)")
    ap.add_argument("--first-frame", type=int, default=0)
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    ap.add_argument("--lowpass", type=float, default=6.0, help="coordinate low-pass cut-off in Hz (default 6)")
    ap.add_argument("--strong-reserve", type=float, default=1000.0,
                    help="optimal force of the ground_thorax, elbow and pro_sup reserves (default 1000)")
    ap.add_argument("--shoulder-reserve", type=float, default=0.01,
                    help="optimal force of the shoulder reserves in N m (default 0.01; 0: none)")
    ap.add_argument("--tight-frames", type=int, default=10,
                    help="frames (mid-trial) of the quasi-static SO re-solved at --tight-tolerance (0: skip)")
    ap.add_argument("--tight-tolerance", type=float, default=1e-8,
                    help="Ipopt convergence criterion of that check (OpenSim's default is 1e-4)")
    ap.add_argument("--default-frames", type=int, default=30,
                    help="frames of OpenSim's default pipeline (u = dq/dt) per trial, mid-trial (0: skip)")
    ap.add_argument("--out", type=Path, default=OUT_DEFAULT, help="folder of the CSV/JSON results")
    ap.add_argument("--md", type=Path, default=MD_DEFAULT, help="summary Markdown file")
    ap.add_argument("--work", type=Path, default=None,
                    help="folder for OpenSim's files (default: a new folder in the system temp dir)")
    ap.add_argument("--render-only", action="store_true",
                    help="do not run OpenSim: rewrite the CSV/JSON/Markdown from the files a previous run left in "
                         "--work")
    a = ap.parse_args(argv)
    if a.frames is not None and a.frames < 1:
        ap.error("--frames must be at least 1")
    if a.strong_reserve <= 0:
        ap.error("--strong-reserve must be positive")

    os.environ["MUSCLEFIT_BACKGROUND_COMPILE"] = "0"
    sys.path.insert(0, str(ROOT))
    if a.render_only:
        if a.work is None:
            ap.error("--render-only needs --work")
        a.out.mkdir(parents=True, exist_ok=True)
        runs = [json.loads((a.work / tr / "run.json").read_text()) for tr in a.trials]
        machine = runs[0].get("machine") or machine_info()
        infos = [write_trial(res, a.out, a, res.get("machine", machine)) for res in runs]
        md = render_md(infos, a, machine)
        md += f"\nWhole run: {sum(r['trial_wall_s'] for r in runs):.0f} s (sum of the trials).\n"
        a.md.write_text(md)
        print(md)
        return 0
    from musclefit.crosscheck import opensim_available  # noqa: PLC0415 - numpy-only module

    if not opensim_available():
        print("seth_opensim_so: OpenSim 4.6 is not importable in this Python ('import opensim' failed); "
              "install it (e.g. conda install -c opensim-org opensim=4.6) to run this benchmark.", file=sys.stderr)
        return 2
    for model in MODELS.values():
        if not model.is_file():
            print(f"seth_opensim_so: model file {model} is missing.", file=sys.stderr)
            return 2
    if a.work is None:
        import tempfile  # noqa: PLC0415

        a.work = Path(tempfile.mkdtemp(prefix="seth_opensim_so_"))
    a.work.mkdir(parents=True, exist_ok=True)
    a.out.mkdir(parents=True, exist_ok=True)
    machine = machine_info()
    _log(f"seth_opensim_so: trials {' '.join(a.trials)}, modes {' '.join(a.modes)}, work folder {a.work}")
    t_all = time.perf_counter()
    infos = []
    for trial in a.trials:
        res = run_trial(trial, a, a.work, a.out)
        res["machine"] = machine
        (a.work / trial / "run.json").write_text(json.dumps(res, indent=1) + "\n")
        infos.append(write_trial(res, a.out, a, machine))
    md = render_md(infos, a, machine)
    md += f"\nWhole run: {time.perf_counter() - t_all:.0f} s.\n"
    a.md.parent.mkdir(parents=True, exist_ok=True)
    a.md.write_text(md)
    print()
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
