"""The ``musclefit`` command line.

Commands::

    musclefit solve MOTION [options]     solve every frame of a motion file, write results
    musclefit batch INPUT -o OUTDIR      many trials into one Parquet dataset (every core or a Dask cluster)
    musclefit models [NAME]              shipped models: mass properties, parameters, counts
    musclefit backends                   solver backends, what each takes, which are installed
    musclefit plot RESULTS -o DIR        figures of a results file
    musclefit report RESULTS [-o F]      one self-contained HTML report with an animated 3D shoulder
    musclefit view MODEL [-o F]          the model's 3D view at its reference posture (HTML)
    musclefit run problems/NAME.toml     run a ready-made study and write its report
    musclefit convert-model [--osim F]   write a musclefit model file from DAS4 .osim
    musclefit scale --body-mass-kg M -o F   scale a model to a subject (static trial, sizes, mass)
    musclefit compile [--model M]        compile the model's geometry (faster solves; cached)
    musclefit bench [--quick]            the benchmarks (same as python benchmarks/run.py)

Every command exits with status 0 on success, 1 when some frames were not solved (solve),
2 on bad input (with one message naming the file, row or element, and what to do), 3 on an
internal error (a bug: one line, no traceback unless MUSCLEFIT_DEBUG=1), 130 when interrupted.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time
from pathlib import Path

_STARTED = time.perf_counter()  # when musclefit's command line started (after Python's own start-up)

from . import __version__
from .errors import MusclefitError


def _cmd_models(args) -> int:
    from .model import available_models, load_model

    names = [args.name] if args.name else list(available_models())
    for name in names:
        m = load_model(name, elements=args.elements)
        sp = m.spec
        print(f"model {sp.name}  ({sp.path})")
        print(f"  source: {sp.source}")
        print(f"  citation: {sp.citation}")
        print(f"  parameter set: {sp.parameter_set}; specific tension {sp.specific_tension:g} N/cm^2; "
              f"muscle density {sp.muscle_density:g} g/cm^3")
        print(f"  elements: {m.n_elements} ({args.elements}); groups: {len(m.groups)}")
        print("  bones (mass kg, centre of mass m in the bone frame):")
        for b in sp.bones.values():
            print(f"    {b.name:9s} {b.mass:8.4f}  [{b.com[0]: .4f} {b.com[1]: .4f} {b.com[2]: .4f}]"
                  f"  diag(I) [{b.inertia[0, 0]:.3e} {b.inertia[1, 1]:.3e} {b.inertia[2, 2]:.3e}] kg m^2")
        print("  muscle groups (elements, sum PCSA cm^2, sum F0 N, LoM range m):")
        for g, els in m.groups.items():
            ms = [x for x in m.muscles if x.group == g]
            print(f"    {g:11s} {len(ms):3d}  {sum(x.pcsa_cm2 for x in ms):7.2f}  "
                  f"{sum(x.max_isometric_force for x in ms):8.1f}  "
                  f"{min(x.optimal_fiber_length for x in ms):.4f}-{max(x.optimal_fiber_length for x in ms):.4f}"
                  f"  {ms[0].part}" + (f" (source: {ms[0].source_part})"
                                       if ms[0].source_part and ms[0].source_part != ms[0].part else ""))
        print(f"  total F0: {m.F0.sum():.1f} N; build time {m.build_time:.2f} s"
              f" ({'from cache' if m.build_time < 0.5 else 'built'})")
        if args.parameters:
            import pandas as pd

            with pd.option_context("display.max_rows", None, "display.width", 160):
                print(m.parameters().round(5).to_string())
    return 0


def _cmd_backends(args) -> int:
    from .optim import backends

    print(f"{'backend':12s} {'installed':9s} {'cones':18s} criteria / install")
    for b in backends():
        print(f"{b['name']:12s} {'yes' if b['installed'] else 'no':9s} {str(b.get('cone', '')):18s} "
              f"{', '.join(b['criteria'])}" + ("" if b["installed"] else f"   (install: {b.get('extra', '')})"))
    return 0


def _cmd_convert(args) -> int:
    from .model.convert import convert_das4

    from .model.convert import MODEL_NAMES
    from .sources import DATASETS

    out = args.output or DATASETS / "models" / f"{MODEL_NAMES[args.parameter_set]}.toml"
    from .sources import DAS4_OSIM

    spec = convert_das4(args.osim or DAS4_OSIM, out, parameter_set=args.parameter_set, license_path=args.license)
    print(f"wrote {out}: {len(spec.muscles)} elements, parameter set {spec.parameter_set}")
    return 0


def _cmd_scale(args) -> int:
    from .scale import scale_command

    return scale_command(args)


def _cmd_compile(args) -> int:
    import time

    from .model import load_model

    t0 = time.perf_counter()
    m = load_model(args.model, elements=args.elements, compiled=True)
    print(f"model {m.name} ({m.n_elements} elements): compiled geometry ready in {time.perf_counter() - t0:.1f} s; "
          "later runs use it automatically")
    return 0


def default_output(motion_path) -> Path:
    """Where ``musclefit solve`` writes without ``-o``: ``<motion stem>_results.csv`` in the
    current folder (never beside the input, which may be a dataset or read-only folder)."""
    return Path.cwd() / (Path(motion_path).stem + "_results.csv")


class Signals:
    """SIGINT and SIGTERM (what Ctrl-C, ``timeout`` and batch schedulers send) while a run
    solves: the first one raises KeyboardInterrupt (the run stops and writes what it
    solved); inside :meth:`shield` (a file being written) a signal is recorded and raised
    only once the write is complete; every later signal is recorded only, so that the
    partial file of the interrupted run is written to its end."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.received: list[int] = []
        self.depth = 0
        self.deferred = False
        self._old = {}

    def _handler(self, signum, frame):
        self.received.append(signum)
        if self.depth == 0 and not self.deferred and len(self.received) == 1:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def shield(self):
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1
        if self.depth == 0 and self.received and not self.deferred:
            self.deferred = True  # raised once; what follows is the partial write
            raise KeyboardInterrupt

    def __enter__(self):
        self._old = {s: signal.signal(s, self._handler) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False

    @property
    def name(self) -> str:
        return "SIGTERM" if signal.SIGTERM in self.received else "Ctrl-C"


def _cmd_solve(args) -> int:
    """``musclefit solve``: the motion to a results file, streamed chunk by chunk; owns
    Ctrl-C/SIGTERM (the frames solved are kept in ``NAME.partial.EXT``) and the exit codes
    (0 all solved, 1 frames unsolved, 130 interrupted)."""
    from . import load_model
    from .motion import read_motion
    from .pipeline import RunState, solve_motion_to_file
    from .results import check_output

    motion_path = Path(args.motion)
    out = Path(args.output) if args.output else default_output(motion_path)
    force = bool(getattr(args, "force", False))
    markers = getattr(args, "markers", "auto")
    check_output(out, inputs=[motion_path] + ([Path(markers)] if markers not in ("auto", "opening", "model") else []),
                 force=force)  # before any solving
    model_arg = args.model
    if getattr(args, "body_mass_kg", None) is not None:
        from .scale import scaled_model_file

        model_arg = scaled_model_file(args.model or "das4_shoulder", args.body_mass_kg)
    model = load_model(model_arg, elements=args.elements)
    motion = read_motion(motion_path)
    state = RunState()
    options = dict(criterion=args.criterion, backend=args.backend, mode=args.mode, girdle=args.girdle,
                   hand_load_kg=args.hand_load_kg, gh_constraint=not args.no_gh_constraint, conoid=args.conoid,
                   reserves=args.reserves, cutoff_hz=args.cutoff_hz, progress=not args.quiet, passive=args.passive,
                   strict=getattr(args, "strict", False), markers=markers)
    with Signals() as sig:
        try:
            _, stats, meta = solve_motion_to_file(model, motion, out, force=force, state=state, shield=sig.shield,
                                                  **options)
        except KeyboardInterrupt:
            sig.deferred = True
            if state.complete_path is not None:
                print(f"interrupted ({sig.name}) while the results were being written: the write was finished "
                      f"first, and {state.complete_path} is complete", file=sys.stderr)
            elif state.partial_path is None:
                print(f"interrupted ({sig.name}) before any frame was solved; nothing was written", file=sys.stderr)
            else:
                print(f"interrupted ({sig.name}) after {state.done} of {motion.n_frames} frames; the frames done are "
                      f"in {state.partial_path} (marked partial); no complete results file was written",
                      file=sys.stderr)
            return 130
        except MusclefitError as e:
            if state.partial_path is not None:
                print(f"the {state.done} frames solved before the error are in {state.partial_path} (marked partial)",
                      file=sys.stderr)
            raise e
    print(stats.lines(meta))
    started = getattr(args, "started", None)
    if started is not None:
        print(f"total time: {time.perf_counter() - started:.2f} s since the command started (imports, model, "
              "reading, solving, writing; not the interpreter's own start-up)")
    print(f"results: {out}" + ("" if out.suffix.lower() == ".parquet" else f" (metadata: {out.name}.json)"))
    unsolved = stats.n - stats.solved
    if unsolved and not args.accept_unsolved:
        print(f"{unsolved} frames were not solved (the status and note columns say which and why); to solve "
              "them: --reserves, a stronger parameter set (--model das4_shoulder_osim) or a model scaled to the "
              "subject (musclefit scale); pass --accept-unsolved to exit 0", file=sys.stderr)
        return 1
    return 0


def _cmd_plot(args) -> int:
    from .plots import plot_command

    return plot_command(args)


def _cmd_run(args) -> int:
    from .problems import run_command

    return run_command(args)


def _cmd_bench(args) -> int:
    import runpy

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "run.py"
    if not script.exists():
        raise MusclefitError(f"{script}: the benchmark script is not there (it ships with the source tree)")
    sys.argv = [str(script)] + (["--quick"] if args.quick else []) + list(args.bench_args)
    runpy.run_path(str(script), run_name="__main__")
    return 0


def _cutoff(text: str):
    """--cutoff-hz: a frequency in Hz or 'auto'."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a frequency in Hz nor 'auto'") from None


#: Subcommands whose parsers live in their own (larger) modules: imported only when the
#: command is one of them, or unknown (``--help``, a typo): 0.1 s of every other command's start-up.
_OWN_MODULE_COMMANDS = {"batch": "batch", "ik-osim": "ik_osim", "report": "report", "view": "report"}
#: The subcommands defined in this module.
_LIGHT_COMMANDS = {"solve", "models", "backends", "convert-model", "scale", "compile", "bench", "plot", "run"}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; with ``command`` (the subcommand about to run), the subcommands
    of other modules (:data:`_OWN_MODULE_COMMANDS`) are left out unless it is one of them."""
    def wanted(module):
        return command is None or _OWN_MODULE_COMMANDS.get(command) == module

    p = argparse.ArgumentParser(
        prog="musclefit",
        description="Shoulder muscle and joint forces from measured motion (static optimisation on a "
                    "four-bone CasADi shoulder model).",
        epilog="Example: musclefit solve datasets/motion/seth2019/ABD01.csv -o abd01.csv\n"
               "Run 'musclefit COMMAND --help' for the options of a command.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"musclefit {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    s = sub.add_parser("solve", help="solve every frame of a motion file and write the results",
                       description="Read a motion (CSV, OpenSim .mot/.sto or .trc), solve the static optimisation "
                                   "of every frame and write one row per frame (CSV, Parquet or OpenSim .sto, by "
                                   "the extension of -o).")
    s.add_argument("motion", help="motion file: .csv (musclefit motion v1), .mot/.sto (OpenSim coordinates of "
                                  "DAS4 or the Seth 2019 model), .trc or .c3d (landmarks)")
    s.add_argument("--model", default=None, help="model name (see 'musclefit models') or model file "
                                                 "(default: das4_shoulder)")
    s.add_argument("--elements", default="all", choices=["all", "shoulder"],
                   help="all (default) = with biceps and triceps long head (103 in DAS4), shoulder = the 96 "
                        "of seed 001's parts")
    from .optim.backends import REGISTRY
    from .optim.criteria import criteria

    s.add_argument("--criterion", default="activation2",
                   help="what the muscles minimise (the registered criteria): "
                        + "; ".join(f"{c.name} ({c.description})" for c in criteria.values())
                        + " (default: activation2)")
    s.add_argument("--backend", default="auto",
                   help="solver: auto (default: the fastest installed one that takes the criterion), "
                        + ", ".join(REGISTRY) + " ('musclefit backends' lists them)")
    s.add_argument("--mode", default="static", choices=["static", "dynamic"],
                   help="static (default): gravity and the hand load only; dynamic: adds the bones' inertia "
                        "(Newton-Euler) and the muscles' force-velocity bounds, from low-pass-filtered "
                        "derivatives of the measured motion")
    s.add_argument("--body-mass-kg", type=float, default=None,
                   help="scale the model to this body mass first (segment masses and muscle strength; no "
                        "geometry: use 'musclefit scale' with a static trial for that; default: the model as it is)")
    s.add_argument("--hand-load-kg", type=float, default=None,
                   help="mass in the hand, kg (default: the file's load.hand_kg column, else 0)")
    s.add_argument("--girdle", default=None, choices=["measured", "rhythm", "song2018", "closed-chain", "ik"],
                   help="where clavicle and scapula come from: measured (the file's), rhythm (de Groot & Brand "
                        "2001's in-vivo regression on the humerus, the scapula put on the thorax ellipsoid), "
                        "song2018 (Song et al. 2018's rhythm as published), closed-chain (Song's, put on the "
                        "ellipsoid), ik (a .trc/.c3d: the model fitted to the landmarks, TS and AI on the "
                        "ellipsoid, the fit's error in ik.* columns); default: ik for a .trc/.c3d with the "
                        "scapula's landmarks, else measured if the file has clavicle and scapula angles, else "
                        "rhythm")
    s.add_argument("--markers", default="auto", metavar="WHERE",
                   help="with --girdle ik, the markers fitted: auto (default: the model's placed markers if its "
                        "file has them, else markers placed on the trial's opening static frames, else the "
                        "model's landmarks, with a warning), opening (placed on the opening static frames), "
                        "model (the model's own), or a static trial .trc/.c3d to place them on (as OpenSim's "
                        "marker placement)")
    s.add_argument("--no-gh-constraint", action="store_true", help="drop the glenohumeral stability constraint")
    s.add_argument("--conoid", action=argparse.BooleanOptionalAction, default=None,
                   help="include the conoid ligament (tension only; default: with --passive, else not)")
    s.add_argument("--reserves", action="store_true", help="solve infeasible frames with penalised reserve actuators")
    s.add_argument("--passive", action="store_true",
                   help="the passive model: the muscles' passive force-length curve in their bounds and the "
                        "conoid ligament (off by default; see README)")
    s.add_argument("--accept-unsolved", action="store_true", help="exit 0 even if some frames were not solved")
    s.add_argument("--cutoff-hz", type=_cutoff, default="auto",
                   help="low-pass cut-off frequency of the derivatives in dynamic mode, Hz, or auto (default: "
                        "auto, chosen per recording by Winter's residual analysis of the bone rotations)")
    s.add_argument("-o", "--output", default=None,
                   help="results file, .csv, .parquet or .sto by its extension (default: <motion stem>_results.csv "
                        "in the current folder); .csv and .sto get their metadata in a NAME.json sidecar")
    s.add_argument("--strict", action="store_true",
                   help="refuse a motion with a physiologically implausible frame (angles beyond 360 deg, bone "
                        "speeds above 3000 deg/s or jumps above 90 deg a frame, elbow outside -15..175 deg, hand "
                        "loads above 50 kg; default: solve such frames and flag them in the 'implausible' column)")
    s.add_argument("--force", action="store_true",
                   help="replace an existing output that is not a musclefit results file (default: refuse; an "
                        "input of the run or a write-protected file is never replaced)")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bar (none is shown when stderr is not "
                                                              "a terminal either)")
    s.set_defaults(func=_cmd_solve)

    if wanted("batch"):
        from .batch import add_parser as _add_batch

        _add_batch(sub)

    m = sub.add_parser("models", help="list models: mass properties, muscle parameters, element counts")
    m.add_argument("name", nargs="?", default=None, help="a model name or file (default: every shipped model)")
    m.add_argument("--elements", default="all", choices=["all", "shoulder"],
                   help="all (default) or shoulder (without biceps and triceps long head)")
    m.add_argument("--parameters", action="store_true", help="print every element's parameters")
    m.set_defaults(func=_cmd_models)

    b = sub.add_parser("backends", help="solver backends, their criteria, and which are installed")
    b.set_defaults(func=_cmd_backends)

    pl = sub.add_parser("plot", help="figures of a results file (PNG)")
    pl.add_argument("results", help="results file written by musclefit solve (.csv, .parquet or .sto)")
    pl.add_argument("-o", "--output", required=True, help="folder for the PNG files")
    pl.set_defaults(func=_cmd_plot)

    r = sub.add_parser("run", help="run a study from problems/ and write its results and report")
    r.add_argument("problem", help="problems/NAME.toml")
    r.add_argument("-o", "--output", default=None, help="output folder (default results/NAME)")
    r.set_defaults(func=_cmd_run)

    c = sub.add_parser("convert-model", help="write musclefit's model file from das4_v4.osim")
    c.add_argument("--osim", default=None,
                   help="path of das4_v4.osim (default: the copy shipped in datasets/sources/das4/)")
    c.add_argument("--license", default=None, help="the source's licence file (default: das4_v4.LICENSE beside it)")
    c.add_argument("--parameter-set", default="das4_calibrated", choices=["das4_calibrated", "barrientos2005", "osim"],
                   help="muscle parameters: das4_calibrated (default: the source's F0, fibre and tendon lengths "
                        "calibrated to a physiological fibre range over the subject's range of motion), "
                        "barrientos2005 (seed 001's PCSA table at 30 N/cm^2) or osim (the source file's own)")
    c.add_argument("-o", "--output", default=None,
                   help="model file to write (default: datasets/models/das4_shoulder.toml, "
                        "das4_shoulder_barrientos2005.toml or das4_shoulder_osim.toml by the parameter set)")
    c.set_defaults(func=_cmd_convert)

    sc = sub.add_parser("scale", help="scale a model to a subject (body mass, static trial or sizes) and write it",
                        description="Scale a model to a subject as OpenSim's ScaleTool does (per-bone factors from "
                                    "landmark distances), with segment masses from body mass (de Leva 1996) and "
                                    "fibre and tendon lengths that keep each muscle's operating range; writes a "
                                    "model file for 'musclefit solve --model FILE'.")
    sc.add_argument("--body-mass-kg", type=float, required=True, help="the subject's body mass, kg (required)")
    sc.add_argument("--model", default=None, help="template model name or file (default: das4_shoulder)")
    sc.add_argument("--static", default=None,
                    help="static trial with ISB landmarks (.trc, .c3d, or a CSV of NAME.x/.y/.z in m); default: "
                         "none (mass-only scaling unless --size or --height-m)")
    sc.add_argument("--no-place-markers", action="store_true",
                    help="with --static: do not place the subject's markers on the scaled model (default: they are "
                         "placed at the static posture, as OpenSim's marker placement, and written as [markers], "
                         "which inverse kinematics then fits instead of the bony landmarks)")
    sc.add_argument("--size", action="append", default=None, metavar="MEASUREMENT=METRES",
                    help="a subject distance instead of a static trial, e.g. humerus=0.31 (GH to the lateral "
                         "epicondyle); repeatable; measurements: thorax_height, thorax_depth, thorax_width, "
                         "clavicle, scapula, humerus, forearm (default: none)")
    sc.add_argument("--height-m", type=float, default=None,
                    help="stature, m: uniform scaling when no trial or sizes are given (default: none)")
    sc.add_argument("--sex", default="male", choices=["male", "female"],
                    help="column of de Leva's segment-mass table (default: male)")
    sc.add_argument("--method", default="exact", choices=["exact", "opensim"],
                    help="cross-bone measurements: exact (default: solved given the other bones) or opensim "
                         "(ratio to the template's distance, as OpenSim's ScaleTool)")
    sc.add_argument("--name", default=None, help="the scaled model's name (default: the output file's stem)")
    sc.add_argument("--force", action="store_true", help="replace an existing file that is not a model file")
    sc.add_argument("-o", "--output", required=True, help="model file to write (.toml)")
    sc.set_defaults(func=_cmd_scale)

    cp = sub.add_parser("compile", help="compile the model's geometry to machine code (about 9x faster a frame on "
                                        "DAS4; cached)")
    cp.add_argument("--model", default=None, help="model name or file (default: das4_shoulder)")
    cp.add_argument("--elements", default="all", choices=["all", "shoulder"], help="all (default) or shoulder")
    cp.set_defaults(func=_cmd_compile)

    be = sub.add_parser("bench", help="run the benchmarks (writes benchmarks/results/)")
    be.add_argument("--quick", action="store_true", help="a few frames per backend (smoke test)")
    be.epilog = "Further options go to benchmarks/run.py (--out DIR, --name NAME, --no-opensim, ...)."
    be.set_defaults(func=_cmd_bench)

    if wanted("ik_osim"):
        from .ik_osim import add_parser as _add_ik_osim

        _add_ik_osim(sub)
    if wanted("report"):
        from .report import add_parsers as _report_parsers

        _report_parsers(sub)
    return p


def _command_of(argv) -> str | None:
    """The subcommand word of ``argv`` if it names one of the light commands, else None."""
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    return words[0] if words and (words[0] in _LIGHT_COMMANDS or words[0] in _OWN_MODULE_COMMANDS) else None


def main(argv: list[str] | None = None) -> int:
    parser = build_parser(_command_of(argv))
    args, extra = parser.parse_known_args(argv)
    if extra and getattr(args, "command", None) != "bench":
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    args.bench_args = extra
    args.started = _STARTED
    import logging
    import warnings

    def _show(message, category, filename, lineno, file=None, line=None):  # one line, no source excerpt
        print(f"musclefit {args.command}: warning: {message}", file=sys.stderr)

    warnings.showwarning = _show
    logging.basicConfig(format="%(message)s", level=logging.WARNING)  # the messages name musclefit themselves
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except MusclefitError as e:
        print(f"musclefit {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"musclefit {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the output went to a pager or `head` that closed: nothing to say
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except OSError as e:  # disk full, permissions, a vanished file: say which and what happened
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"musclefit {args.command}: error: {where}{e.strerror or e}; check the path, its permissions and the "
              "free disk space", file=sys.stderr)
        return 2
    except Exception as e:  # noqa: BLE001  the last net: no traceback reaches a user
        import traceback

        tb = traceback.extract_tb(e.__traceback__)[-1]
        print(f"musclefit {args.command}: internal error: {type(e).__name__}: {e} (at {Path(tb.filename).name}:"
              f"{tb.lineno}); this is a musclefit bug: please report it with the command you ran "
              "(MUSCLEFIT_DEBUG=1 shows the traceback)", file=sys.stderr)
        if os.environ.get("MUSCLEFIT_DEBUG"):
            raise
        return 3


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
