"""The topology as data: equations and unknowns derived from segments and reactions.

Small problems with known answers first (a two-segment chain in the plane), then the DAS4
layout, which must come out exactly as it was written out by hand before."""
import numpy as np
import pytest

from musclefit import statics
from musclefit.errors import ModelFileError
from musclefit.model.osim_shoulder import constraint_basis
from musclefit.model.topology import Reaction, Segment, Topology, check_topology, das4_topology


def _two_bar():
    segs = (Segment("upper", ("upper",), "hip"), Segment("lower", ("lower",), "knee"))
    reacts = (Reaction("hip", "ball", "thorax", "upper", ("hip.x", "hip.y", "hip.z")),
              Reaction("knee", "ball", "upper", "lower", ("knee.x", "knee.y", "knee.z")),
              Reaction("floor", "contact", "thorax", "lower", ("floor.toe",)),
              Reaction("strap", "ligament", "upper", "lower", ("strap",), optional=True))
    return check_topology(Topology(segs, reacts), "two bars")


class _Toy:
    def __init__(self, top):
        self.topology = top
        self.element_names = ()
        self.n_elements = 0


def test_layout_of_a_toy_chain_names_blocks_and_bounds():
    top = _two_bar()
    lay = statics.make_layout(_Toy(top), conoid=False)
    assert lay.names == ("hip.x", "hip.y", "hip.z", "knee.x", "knee.y", "knee.z", "floor.toe")
    assert lay.eq_names[:3] == ("upper.force.x", "upper.force.y", "upper.force.z") and lay.n_eq == 12
    assert np.array_equal(lay.lower_bounds(), [-np.inf] * 6 + [0.0])
    on = statics.make_layout(_Toy(top), conoid=True)
    assert on.names[-1] == "strap" and on.lower_bounds()[-1] == 0.0
    with pytest.raises(KeyError, match="no reaction 'gh'"):
        lay.gh


def test_reaction_columns_of_a_toy_chain_by_hand():
    """Hip at the origin, knee at (1, 0, 0), toe contact at (2, 0, 0) pushing up (+y), a
    strap from (0.5, 0, 0) on the upper bar to (1.5, 1, 0) on the lower one."""
    top = _two_bar()
    lay = statics.make_layout(_Toy(top), conoid=True)
    hip, knee, toe = np.zeros(3), np.array([1.0, 0, 0]), np.array([2.0, 0, 0])
    po, pi = np.array([0.5, 0, 0]), np.array([1.5, 1.0, 0])
    data = {"centres": {"hip": hip[None], "knee": knee[None]},
            "contact": {"floor": (toe[None, None], np.array([[[0.0, 1.0, 0.0]]]))},
            "ligament": {"strap": (po[None], pi[None])}, "constraint": {}}
    A = statics.reaction_matrix(lay, data, 1)[0]
    # the hip force acts on the upper bar at its own reference point: no moment
    assert np.array_equal(A[0:3, 0:3], np.eye(3)) and np.array_equal(A[3:6, 0:3], np.zeros((3, 3)))
    # the knee force y pushes the lower bar up (+y) and the upper bar down, 1 m from the hip: moment -z
    assert A[7, 4] == 1.0 and A[1, 4] == -1.0 and A[5, 4] == -1.0 and A[11, 4] == 0.0
    # the toe force: on the lower bar, 1 m beyond the knee: moment +z about the knee
    assert A[7, 6] == 1.0 and A[11, 6] == 1.0 and not A[0:6, 6].any()
    # the strap pulls the upper bar towards the lower one along u, and the lower one back
    u = (pi - po) / np.linalg.norm(pi - po)
    np.testing.assert_allclose(A[0:3, 7], u)
    np.testing.assert_allclose(A[6:9, 7], -u)
    np.testing.assert_allclose(A[3:6, 7], np.cross(po - hip, u))
    np.testing.assert_allclose(A[9:12, 7], -np.cross(pi - knee, u))
    # a knee force balanced on both bars: the two bars' force rows add to zero
    np.testing.assert_array_equal(A[0:3, 3:6] + A[6:9, 3:6], np.zeros((3, 3)))


def test_das4_layout_is_the_one_written_out_before(model):
    lay = statics.make_layout(model, conoid=True)
    k = model.n_elements
    assert lay.names == tuple(f"force.{e}" for e in model.element_names) + (
        "sc.x", "sc.y", "sc.z", "ac.x", "ac.y", "ac.z", "gh.x", "gh.y", "gh.z", "st.ts", "st.ai", "conoid")
    assert (lay.sc, lay.ac, lay.gh, lay.st) == (slice(k, k + 3), slice(k + 3, k + 6), slice(k + 6, k + 9),
                                                slice(k + 9, k + 11))
    assert lay.conoid_idx == k + 11 and lay.n == k + 12
    assert lay.eq_names == statics.EQ_NAMES and len(statics.EQ_NAMES) == statics.N_EQ == 18
    assert statics.make_layout(model).conoid_idx is None


@pytest.mark.parametrize("bad, match", [
    (Reaction("gh", "hinge", "scapula", "humerus", ("gh.x",)), "kind 'hinge'"),
    (Reaction("gh", "ball", "scapula", "femur", ("gh.x", "gh.y", "gh.z")), "acts on 'femur'"),
    (Reaction("gh", "ball", "scapula", "humerus", ("gh.x", "gh.y")), "needs 3 unknowns"),
    (Reaction("gh", "ball", "humerus", "humerus", ("gh.x", "gh.y", "gh.z")), "to itself"),
])
def test_a_topology_the_statics_cannot_express_is_refused_by_name(bad, match):
    top = das4_topology()
    reacts = tuple(bad if r.name == "gh" else r for r in top.reactions)
    with pytest.raises(ModelFileError, match=match):
        check_topology(Topology(top.segments, reacts), "model.osim")


def test_a_topology_with_no_freedom_left_is_refused():
    top = das4_topology()
    welds = tuple(Reaction(f"w{i}", "constraint", "thorax", "clavicle", tuple(f"w{i}.{j}" for j in range(6)))
                  for i in range(2))
    with pytest.raises(ModelFileError, match="leave nothing for the muscles"):
        check_topology(Topology(top.segments, top.reactions + welds), "model.osim")


def test_a_missing_moment_reference_is_named():
    top = das4_topology()
    with pytest.raises(ModelFileError, match="reaction 'gh'"):
        check_topology(Topology(top.segments, tuple(r for r in top.reactions if r.name != "gh")), "model.osim")


def test_constraint_basis_does_no_work_and_is_orthonormal():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(50, 6, 4))
    B = constraint_basis(J, (0, 1), rotational=False)
    assert B.shape == (50, 6, 2)
    assert np.abs(np.einsum("nij,nik->njk", J, B)).max() < 1e-12  # no power on any allowed twist
    np.testing.assert_allclose(np.einsum("nij,nik->njk", B, B), np.broadcast_to(np.eye(2), (50, 2, 2)), atol=1e-12)
    # a joint turning about two axes at a fixed centre: three forces and the moment along the third axis
    w = rng.normal(size=(50, 3, 2))
    Jr = np.concatenate([np.zeros((50, 3, 2)), w], axis=1)
    Br = constraint_basis(Jr, (2,), rotational=True)
    assert np.array_equal(Br[:, :3, :3], np.broadcast_to(np.eye(3), (50, 3, 3)))
    axis = np.cross(w[:, :, 0], w[:, :, 1])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs(np.einsum("ni,ni->n", Br[:, 3:, 3], axis)), 1.0, atol=1e-12)
