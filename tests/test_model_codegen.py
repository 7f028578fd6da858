"""How the compiled geometry is generated and kept: common subexpressions merged before
the C is written (the same function), and a library of an earlier compile tag removed."""
from __future__ import annotations

import numpy as np


def test_merged_geometry_is_the_same_function_with_fewer_instructions():
    """The C is generated from the geometry with common subexpressions merged: the same
    numbers, bit for bit, from fewer operations (a toy SX function with repeated terms)."""
    import casadi as ca

    import musclefit.model as mm

    R = ca.SX.sym("R", 3, 3)
    e = ca.SX.sym("e")
    u = ca.sin(e) * R[0, 0] + ca.sqrt(R[1, 1] ** 2 + R[2, 2] ** 2)
    v = ca.sin(e) * R[0, 0] * ca.sqrt(R[1, 1] ** 2 + R[2, 2] ** 2)
    f = ca.Function("geometry", [R, e], [ca.vertcat(u, v, ca.sin(e) * R[0, 0])], ["R", "e"], ["L"])
    g = mm._merged(f)
    assert g.n_instructions() < f.n_instructions()
    assert g.name_in() == f.name_in() and g.name_out() == f.name_out() and g.name() == "geometry"
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, y = rng.normal(size=(3, 3)), rng.normal()
        assert np.array_equal(np.asarray(f(x, y)), np.asarray(g(x, y)))


def test_a_library_of_an_older_compile_tag_is_removed_when_its_replacement_is_stored(tmp_path):
    """The build key does not change with the compile flags, so the library of an earlier
    tag (``-geometry-O2.so``) would stay in the cache forever: it goes when the new one is
    stored; another build's library and the new one stay."""
    import musclefit.model as mm
    from musclefit.model.cache import CacheFolder

    folder = CacheFolder(tmp_path)
    key, other_key = "0123456789abcdef", "fedcba9876543210"
    new = folder.entry("das4_shoulder", key, f"-geometry{mm.COMPILE_OPT}.so")
    old = folder.entry("das4_shoulder", key, "-geometry-O2.so")
    other = folder.entry("das4_shoulder", other_key, "-geometry-O2.so")
    for p in (new, old, other):
        p.write_bytes(b"\x7fELF")
        folder.manifest(p).write_text("{}")
    mm._discard_other_tags(folder, new)
    assert new.exists() and folder.manifest(new).exists()
    assert not old.exists() and not folder.manifest(old).exists()
    assert other.exists()


def test_a_compiler_without_the_flags_compiles_at_plain_O2(tmp_path):
    """A C compiler that refuses ``-fno-semantic-interposition`` (an old or another one) is run
    again with plain -O2 instead of failing the compile."""
    import os
    import stat

    import musclefit.model as mm

    log = tmp_path / "calls.txt"
    cc = tmp_path / "oldcc"
    cc.write_text("#!/bin/sh\n"
                  f"echo \"$@\" >> {log}\n"
                  "for a in \"$@\"; do case \"$a\" in -fno-semantic-interposition) "
                  "echo 'unrecognized option' >&2; exit 1;; esac; done\n"
                  "while [ $# -gt 1 ]; do shift; done; : > \"$1\"\n")
    cc.chmod(cc.stat().st_mode | stat.S_IEXEC)
    src, out = tmp_path / "g.c", tmp_path / "g.so"
    src.write_text("int f(void) { return 1; }\n")
    r = mm._run_compiler(str(cc), src, out)
    calls = log.read_text().splitlines()
    assert r.returncode == 0 and out.exists() and len(calls) == 2
    assert "-fno-semantic-interposition" in calls[0] and calls[1].split()[0] == "-O2"
    assert "-fno-semantic-interposition" not in calls[1]
    assert os.fspath(src) in calls[1]
