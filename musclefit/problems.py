"""The ``problems/`` catalogue: ready-made studies, each a TOML file with stored results.

A problem file has three parts (the format the team agreed on)::

    [problem]                       # what and where from
    name = "barrientos2005_abduction"       # must equal the file's stem
    kind = "barrientos2005_abduction"       # a key of RUNNERS
    title = "..."
    source = "..."

    [parameters]                    # whatever the runner of this kind reads

    [[expected]]                    # one table per reported quantity
    quantity = "peak_deltoid_force_N"
    unit = "N"
    paper = 127.5                   # optional: the published figure
    paper_source = "..."            # optional: where it is printed
    value = 211.3                   # musclefit's stored result
    rtol = 1e-3                     # relative tolerance of the check
    note = "why musclefit and the paper differ"

A runner is ``run(problem: dict, outdir: pathlib.Path) -> dict[str, float]``: it writes
its results and ``report.md`` into ``outdir`` and returns every quantity it computed.
:func:`run_problem` then checks each ``[[expected]]`` entry: a quantity passes when

.. math:: |v_\\text{musclefit} - v_\\text{stored}| \\le \\text{rtol}\\,|v_\\text{stored}|

(``math.isclose`` with ``rel_tol = rtol``; when ``rtol = 0`` the test is
``|v - v_stored| <= 1e-9``, for flags and integer counts). A stored value is
musclefit's own earlier result, not the paper's: the check guards against silent
changes; the paper's figure is printed beside it for the reader.

Usage::

    musclefit run problems/barrientos2005_abduction.toml [-o DIR]

    from musclefit.problems import run_problem
    out = run_problem("problems/seth2019_abduction.toml", outdir="results/seth")
    out["passed"], out["checks"][0]
"""
from __future__ import annotations

import importlib
import json
import math
import numbers
import pathlib
import time
import tomllib
from typing import Any

from .errors import MusclefitError

__all__ = ["RUNNERS", "load_problem", "run_problem", "run_command", "runner_of", "format_checks",
           "update_stored_values", "ABS_TOL_EXACT"]

#: kind -> "module:function"; imported only when a problem of that kind is run, so that
#: listing or validating problem files never imports CasADi, OpenSim or matplotlib.
RUNNERS: dict[str, str] = {
    "serial_chain_deltoid": "musclefit.serial.mejia2025:run",
    "song2018_rhythm": "musclefit.girdle.runners:run_song2018_rhythm",
    "niyetkaliyev2017_abduction": "musclefit.girdle.runners:run_niyetkaliyev2017_abduction",
    "barrientos2005_abduction": "musclefit.studies.barrientos2005:run",
    "seth2019_trials": "musclefit.studies.seth2019:run",
    "invivo_gh_force": "musclefit.studies.invivo_gh:run",
    "girdle_bonepin": "musclefit.studies.girdle_bonepin:run",
    "seth2019_peers": "musclefit.studies.peers:run",
}

#: absolute tolerance of a check whose rtol is 0 (flags, counts, exact constants)
ABS_TOL_EXACT = 1e-9


def _fail(path: pathlib.Path, what: str) -> MusclefitError:
    return MusclefitError(f"{path}: {what}")


def load_problem(path) -> dict:
    """Read and validate a problem file.

    Parameters
    ----------
    path : str or path-like
        ``problems/NAME.toml``.

    Returns
    -------
    dict
        The parsed TOML, with ``problem``, ``parameters`` (``{}`` if absent) and
        ``expected`` (``[]`` if absent) present, and ``problem["path"]`` set to the file.

    Raises
    ------
    MusclefitError
        One message naming the file, for: a missing file, text that is not TOML, no
        ``[problem]`` table, an unknown ``kind`` (the known kinds are listed), a ``name``
        that is not the file's stem, or a malformed ``[[expected]]`` entry (named by its
        position and quantity).
    """
    path = pathlib.Path(path)
    if not path.is_file():
        hint = "" if path.suffix == ".toml" else " (problem files end in .toml)"
        raise _fail(path, f"no such problem file{hint}; the shipped ones are in problems/")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise _fail(path, f"is not valid TOML ({e}); fix the line named") from None
    except UnicodeDecodeError as e:
        raise _fail(path, f"is not UTF-8 text ({e})") from None
    meta = data.get("problem")
    if not isinstance(meta, dict):
        raise _fail(path, "has no [problem] table; a problem file starts with [problem] name = ..., kind = ...")
    kind = meta.get("kind")
    if kind not in RUNNERS:
        raise _fail(path, f"[problem] kind = {kind!r} is not a known kind; known kinds: {', '.join(sorted(RUNNERS))}")
    name = meta.get("name")
    if name != path.stem:
        raise _fail(path, f"[problem] name = {name!r} differs from the file name; set name = {path.stem!r} "
                          f"or rename the file to {name}.toml")
    params = data.setdefault("parameters", {})
    if not isinstance(params, dict):
        raise _fail(path, "[parameters] must be a table")
    expected = data.setdefault("expected", [])
    if not isinstance(expected, list):
        raise _fail(path, "'expected' must be an array of tables ([[expected]])")
    seen: set[str] = set()
    for k, e in enumerate(expected, 1):
        q = e.get("quantity") if isinstance(e, dict) else None
        where = f"[[expected]] entry {k}" + (f" ({q})" if q else "")
        if not isinstance(q, str) or not q:
            raise _fail(path, f"{where} has no quantity name")
        if q in seen:
            raise _fail(path, f"{where}: quantity {q!r} appears twice; keep one entry per quantity")
        seen.add(q)
        for key in ("value", "rtol"):
            v = e.get(key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise _fail(path, f"{where}: {key} = {v!r} must be a finite number")
        if e["rtol"] < 0:
            raise _fail(path, f"{where}: rtol = {e['rtol']!r} must be >= 0")
        p = e.get("paper")
        if p is not None and (isinstance(p, bool) or not isinstance(p, (int, float))):
            raise _fail(path, f"{where}: paper = {p!r} must be a number (put words in paper_source or note)")
    meta["path"] = str(path)
    return data


def runner_of(kind: str):
    """The runner function of a problem kind (imported on first use)."""
    if kind not in RUNNERS:
        raise MusclefitError(f"problem kind {kind!r} is not known; known kinds: {', '.join(sorted(RUNNERS))}")
    mod, func = RUNNERS[kind].split(":")
    return getattr(importlib.import_module(mod), func)


def _matches(got: float, stored: float, rtol: float) -> bool:
    if got is None:
        return False
    try:
        got = float(got)
    except (TypeError, ValueError):
        return False
    if not math.isfinite(got):
        return False
    if rtol == 0:
        return abs(got - stored) <= ABS_TOL_EXACT
    return math.isclose(got, stored, rel_tol=rtol, abs_tol=0.0)


def run_problem(path, outdir=None) -> dict[str, Any]:
    """Run a problem file through its runner and check its stored values.

    Parameters
    ----------
    path : str or path-like
        The problem file.
    outdir : str or path-like, optional
        Where the runner writes; default ``results/<name>`` (relative to the working
        directory), created if needed.

    Returns
    -------
    dict
        ``name``, ``kind``, ``outdir``, ``report`` (path of ``report.md`` or None),
        ``values`` (every quantity the runner returned), ``checks`` (one dict per
        ``[[expected]]`` entry: quantity, unit, value, paper, expected, rtol, ok, note),
        ``passed`` (all checks ok), ``n_failed``, ``wall_time_s``. The same checks are
        written to ``outdir/checks.json``.
    """
    import os
    import shutil

    from .tracked import Tracked, nearest

    problem = load_problem(path)
    meta = problem["problem"]
    out = pathlib.Path(outdir) if outdir is not None else pathlib.Path("results") / meta["name"]
    if out.exists() and not out.is_dir():
        raise MusclefitError(f"{out}: exists and is not a folder; choose another -o")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise MusclefitError(f"{out}: cannot create the output folder ({e}); choose another -o") from None
    run = runner_of(meta["kind"])
    # The runner writes into a staging folder; its files land in ``out`` only when the run
    # succeeded and every [parameters] key was one the runner reads: a misspelt key or a
    # failing input check leaves nothing behind, not half a study.
    def _missing(k, table):
        near = nearest(k, dict.keys(table))
        return MusclefitError(f"{meta['path']}: [parameters] needs {k} = ..."
                              + (f" (the file has {near!r}: a misspelling?)" if near else ""))

    problem["parameters"] = Tracked(problem["parameters"], "parameters", _missing)
    stage = out.parent / f".{out.name}.staging{os.getpid()}"
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir()
    started = time.time()
    t0 = time.perf_counter()
    try:
        values = run(problem, stage)
        _check_values(values, meta)
        params = problem["parameters"]
        unread = [k for k in dict.keys(params) if k not in params.asked]  # top-level keys: a table's
        if unread:                                                        # entries are the runner's to pick
            near = nearest(unread[0], params.asked)
            raise MusclefitError(f"{meta['path']}: [parameters] {unread[0]} is not a parameter of kind "
                                 f"{meta['kind']!r}" + (f" (did you mean {near!r}?)" if near else "")
                                 + "; remove it or correct its name")
        out.mkdir(parents=True, exist_ok=True)
        for f in sorted(stage.rglob("*")):
            dest = out / f.relative_to(stage)
            if f.is_dir():
                dest.mkdir(parents=True, exist_ok=True)
            else:
                dest.parent.mkdir(parents=True, exist_ok=True)
                os.replace(f, dest)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    wall = time.perf_counter() - t0
    checks = []
    for e in problem["expected"]:
        q = e["quantity"]
        got = values.get(q)
        checks.append(dict(quantity=q, unit=e.get("unit", ""), value=None if got is None else float(got),
                           paper=e.get("paper"), paper_source=e.get("paper_source", ""), expected=float(e["value"]),
                           rtol=float(e["rtol"]), ok=_matches(got, float(e["value"]), float(e["rtol"])),
                           missing=got is None, note=e.get("note", "")))
    report = out / "report.md"
    # a report.md left by an earlier run is not this run's report
    fresh = report.exists() and report.stat().st_mtime >= started - 1.0
    res = dict(name=meta["name"], kind=meta["kind"], problem_file=meta["path"], outdir=str(out),
               report=str(report) if fresh else None, values={k: float(v) for k, v in values.items()},
               checks=checks, passed=all(c["ok"] for c in checks), n_failed=sum(not c["ok"] for c in checks),
               wall_time_s=wall)
    (out / "checks.json").write_text(json.dumps(res, indent=1, default=str) + "\n")
    return res


def _check_values(values, meta) -> None:
    if not isinstance(values, dict):
        raise MusclefitError(f"{meta['path']}: the runner of kind {meta['kind']!r} returned "
                             f"{type(values).__name__}, not a dict of quantities")
    bad = [k for k, v in values.items() if isinstance(v, bool) or not isinstance(v, numbers.Real)]
    if bad:
        raise MusclefitError(f"{meta['path']}: the runner of kind {meta['kind']!r} returned non-numeric values for "
                             f"{', '.join(map(str, bad[:5]))}; a runner returns {{quantity: float}}")


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return f"{v:.6g}"


def format_checks(res: dict) -> str:
    """The plain-text table run_command prints (quantity, musclefit, paper, expected, ok)."""
    rows = [("quantity", "unit", "musclefit", "paper", "expected", "ok")]
    for c in res["checks"]:
        rows.append((c["quantity"], c["unit"], "missing" if c["missing"] else _fmt(c["value"]), _fmt(c["paper"]),
                     _fmt(c["expected"]) + (f" (rtol {c['rtol']:g})" if c["rtol"] else " (exact)"),
                     "ok" if c["ok"] else "FAIL"))
    w = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(s.ljust(w[i]) for i, s in enumerate(r)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * x for x in w))
    return "\n".join(lines)


def run_command(args) -> int:
    """``musclefit run PROBLEM [-o DIR]``: run, print the checks, exit 0 / 1.

    Returns 0 when every stored expectation is met and 1 when one is not. Bad input
    raises :class:`MusclefitError`, which the CLI turns into exit status 2.
    """
    res = run_problem(args.problem, getattr(args, "output", None))
    print(f"{res['name']} ({res['kind']}): {len(res['checks'])} stored quantities, "
          f"{res['wall_time_s']:.1f} s")
    print(format_checks(res))
    print(f"report: {res['report'] or '(the runner wrote no report.md)'}")
    print(f"results in {res['outdir']}")
    if not res["passed"]:
        bad = [c["quantity"] for c in res["checks"] if not c["ok"]]
        print(f"{len(bad)} stored value(s) not reproduced: {', '.join(bad)}. If a deliberate model change "
              f"moved them, update the value lines of {res['problem_file']} (see the report for why)")
        return 1
    return 0


def update_stored_values(path, values: dict[str, float], digits: int = 9, only_failing: bool = True) -> list[str]:
    """Rewrite the ``value = ...`` line of ``[[expected]]`` entries from ``values``.

    For the maintainer after a deliberate model change: the rest of the file (comments,
    notes, paper figures) is left byte for byte. Values are written with ``digits``
    significant digits; integers stay integers. With ``only_failing`` (the default) an
    entry still within its rtol is left alone, so the diff shows only what moved.
    Returns the quantities changed.
    """
    path = pathlib.Path(path)
    stored = {e["quantity"]: e for e in load_problem(path)["expected"]}  # refuses a malformed file
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    changed: list[str] = []
    in_exp = False
    quantity = None
    value_line = None

    def flush():
        if in_exp and quantity in values and value_line is not None:
            e = stored.get(quantity)
            if only_failing and e is not None and _matches(values[quantity], float(e["value"]), float(e["rtol"])):
                return
            v = float(values[quantity])
            new = repr(int(v)) + ".0" if v.is_integer() and abs(v) < 1e15 else f"{v:.{digits}g}"
            old = lines[value_line]
            text = old.split("=", 1)[0] + "= " + new + "\n"
            if text != old:
                lines[value_line] = text
                changed.append(quantity)

    for k, line in enumerate(lines):
        s = line.strip()
        if s.startswith("["):
            flush()
            in_exp, quantity, value_line = s == "[[expected]]", None, None
        elif in_exp and s.startswith("quantity"):
            quantity = tomllib.loads(s)["quantity"]
        elif in_exp and s.split("=", 1)[0].strip() == "value":
            value_line = k
    flush()
    path.write_text("".join(lines), encoding="utf-8")
    return changed


if __name__ == "__main__":  # pragma: no cover - maintainer tool
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m musclefit.problems",
                                 description="run problem files; --update rewrites their stored values")
    ap.add_argument("problems", nargs="+")
    ap.add_argument("--update", action="store_true", help="store this run's values where they fail their rtol")
    ap.add_argument("--all", action="store_true", help="with --update: rewrite every value, not only failing ones")
    ap.add_argument("-o", "--output", default=None)
    a = ap.parse_args()
    status = 0
    for f in a.problems:
        r = run_problem(f, a.output)
        print(format_checks(r))
        if a.update:
            print(f"{f}: updated {', '.join(update_stored_values(f, r['values'], only_failing=not a.all)) or 'nothing'}")
        status |= 0 if r["passed"] else 1
    sys.exit(status)
