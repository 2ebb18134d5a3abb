"""MLCCSTFilter on its own: pruning is exact, rows hold, bad input is refused, fallbacks report."""

import numpy as np
import pytest

from mlccst_env.errors import ConfigError, InputError
from mlccst_env.geometry import Obstacles, box
from mlccst_env.graph import los_edges
from mlccst_env.shield import MLCCSTFilter, ShieldParams
from mlccst_env.shield.candidates import candidate_graph
from mlccst_env.shield.motion import RobotState
from mlccst_env.shield.rows import problem_rows
from mlccst_env.shield.speed import SpeedSet
from mlccst_env.shield.tree import select_tree
from mlccst_env.shield.verify import check_state
from mlccst_env.world import WorldLimits

OBSTACLES = Obstacles.from_polygons([box([-0.2, -0.6], [0.0, 0.1]), box([0.3, 0.2], [0.5, 0.7])])
WORKSPACE = np.array([[-1.2, -1.0], [1.2, 1.0]])


def random_state(rng, n=10):
    """A collision-free chain of robots (so the LOS graph is connected) and a random u_hat."""
    while True:
        x = np.cumsum(rng.uniform(-0.22, 0.22, (n, 2)), axis=0) + rng.uniform(-0.6, 0.6, 2)
        x = np.clip(x, -0.9, 0.9)
        d = np.linalg.norm(x[:, None] - x[None], axis=2) + np.eye(n)
        if d.min() > 0.1 and OBSTACLES.distance(x).min() > 0.1:
            e = los_edges(x, OBSTACLES, 0.5)
            if len(e) >= n - 1:
                return x, rng.uniform(-0.3, 0.3, (n, 2))


@pytest.mark.parametrize("speed_limit", ["polygon", "box"])
@pytest.mark.parametrize("derivative", ["paper", "exact"])
def test_pruned_and_unpruned_give_the_same_u(speed_limit, derivative):
    rng = np.random.default_rng(7)
    groups = np.repeat([0, 1], 5)
    for _ in range(6):
        x, u_hat = random_state(rng)
        kw = dict(speed_limit=speed_limit, los_derivative=derivative, verify=False)
        pruned = MLCCSTFilter(OBSTACLES, groups, method="mlccst", workspace=WORKSPACE, **kw)
        full = MLCCSTFilter(OBSTACLES, groups, method="mlccst", workspace=WORKSPACE, prune=False,
                            **{k: v for k, v in kw.items()})
        u1, r1 = pruned(x, u_hat)
        u2, r2 = full(x, u_hat)
        assert r1.status == r2.status == "optimal"
        assert r1.rows_total == r2.rows_total and r1.rows_kept < r2.rows_kept
        np.testing.assert_allclose(u1, u2, atol=1e-5)
        # u1 satisfies every unpruned row and the speed limit
        graph = candidate_graph(x, full.setup)
        tree, _ = select_tree(x, u_hat, graph, full.groups, full.setup)
        state = RobotState.of(x, None, full.dynamics)
        base = check_state(x, tree[:0], full.setup)
        rows = problem_rows(state, tree, graph.thickness_of(tree), full.setup, base).rows
        assert rows.residual(u1).min() >= -1e-7
        assert np.all(np.linalg.norm(u1, axis=1) <= full.limits.u_max + 1e-9)


def test_unfiltered_method_returns_u_hat():
    x, u_hat = random_state(np.random.default_rng(0))
    u, rep = MLCCSTFilter(OBSTACLES, np.zeros(10, dtype=int), method="none")(x, u_hat)
    np.testing.assert_array_equal(u, u_hat)
    assert rep.status == "unfiltered" and rep.deviation == 0 and not rep.intervened


def test_report_fields_describe_the_call():
    x, u_hat = random_state(np.random.default_rng(1))
    groups = np.repeat([0, 1], 5)
    u, rep = MLCCSTFilter(OBSTACLES, groups, workspace=WORKSPACE)(x, u_hat)
    assert rep.edges.shape == (9, 2) and rep.spans_team and rep.spans_subgroups.shape == (2,)
    assert rep.deviation == pytest.approx(np.mean(((u - u_hat) ** 2).sum(1)))
    assert rep.rows_kept <= rep.rows_total and sum(rep.row_counts.values()) == rep.rows_kept
    assert rep.time_total >= rep.time_qp >= 0
    assert set(rep.info()) >= {"shield_status", "shield_intervened", "shield_deviation",
                               "shield_spans_team"}


def test_fixed_keeps_its_first_tree_until_reset():
    rng = np.random.default_rng(2)
    x, u_hat = random_state(rng)
    filt = MLCCSTFilter(OBSTACLES, np.zeros(10, dtype=int), method="fixed")
    _, r1 = filt(x, u_hat)
    _, r2 = filt(x, rng.uniform(-0.3, 0.3, (10, 2)))
    np.testing.assert_array_equal(r1.edges, r2.edges)
    filt.reset()
    assert filt._fixed_tree is None


def test_mccst_tree_may_cross_obstacles_but_mlccst_never_does():
    # two robots either side of a wall, within range: only mccst may keep that edge
    x = np.array([[-0.35, -0.3], [0.1, -0.3]])
    u_hat = np.zeros((2, 2))
    _, rm = MLCCSTFilter(OBSTACLES, [0, 0], method="mccst")(x, u_hat)
    _, rl = MLCCSTFilter(OBSTACLES, [0, 0], method="mlccst")(x, u_hat)
    assert rm.edges.tolist() == [[0, 1]]
    assert len(rl.edges) == 0 and not rl.spans_team


def _hard_state(name):
    """A state (found in a unicycle rollout of a built-in map, saved in tests/data) whose QP
    as posed is infeasible: ``held`` (concave, seed 1, step 243) and ``relaxed`` (paper,
    seed 2, step 1150, a packed cluster in a door)."""
    from pathlib import Path

    from mlccst_env.scenarios import load_scenario

    d = np.load(Path(__file__).with_name("data") / "hard_states.npz")
    sc = load_scenario(str(d[f"{name}_scenario"]))
    return sc, d[f"{name}_x"], d[f"{name}_th"], d[f"{name}_u"]


@pytest.mark.parametrize("tier", ["held", "relaxed"])
def test_infeasible_qp_takes_its_tier_keeps_safety_hard_and_says_why(tier):
    from mlccst_env.world import make_dynamics

    sc, x, th, u_hat = _hard_state(tier)
    filt = MLCCSTFilter.from_scenario(sc, method="mlccst", dynamics="unicycle")
    u, rep = filt(x, u_hat, headings=th)
    assert rep.status == tier
    assert rep.message.startswith("QP infeasible") and rep.solver_failures == 0
    assert rep.fallback == (tier == "relaxed")
    # safety stays hard on these tiers: the next state's bodies keep every limit
    dyn = make_dynamics("unicycle")
    x1, th1 = dyn.step(x, th, u, sc.dt)
    assert sc.check_positions(dyn.body_centers(x1, th1)) is None
    # and the tree the report names is still LOS connected after the step
    from mlccst_env.graph import is_connected, los_edges

    bodies = dyn.body_centers(x1, th1)
    e = los_edges(bodies, sc.obstacles, sc.limits.r_comm)
    assert is_connected(len(bodies), e)


def test_a_failing_solver_is_reported_as_a_failure_not_as_infeasible(monkeypatch):
    from mlccst_env.shield.qp import backends

    x = np.array([[0.0, 0.0], [0.48, 0.0]])
    u_hat = np.array([[-0.2, 0.0], [0.2, 0.0]])  # pulls the only edge apart
    filt = MLCCSTFilter(Obstacles.empty(), [0, 0], limits=WorldLimits(r_comm=0.5))
    _, ok = filt(x, u_hat)
    assert ok.status == "optimal" and ok.solver_failures == 0 and ok.intervened

    def crash(*args, **kwargs):
        raise RuntimeError("backend crashed")

    monkeypatch.setattr(backends, "_daqp_raw", crash)
    monkeypatch.setattr(backends, "_backend", crash)
    # the Python path's backends: the compiled fast path calls daqp's C function directly
    # and hands every QP it does not solve to this path (tests/test_fused_filter.py)
    filt.fast_path = None
    u, rep = filt(x, u_hat)
    assert rep.status == "zero" and np.all(u == 0)
    assert rep.solver_failures == 3  # as posed, held and relaxed: each tier's call failed
    assert "QP solver failed (daqp raised RuntimeError: backend crashed)" in rep.message
    assert "infeasible" not in rep.message
    assert rep.info(0, 0)["shield_solver_failures"] == 3


def test_broken_fixed_edge_is_reported_not_fatal():
    filt = MLCCSTFilter(Obstacles.empty(), [0, 0], method="fixed", verify=False)
    x = np.array([[0.0, 0.0], [0.3, 0.0]])
    filt(x, np.zeros((2, 2)))
    u, rep = filt(np.array([[0.0, 0.0], [0.8, 0.0]]), np.zeros((2, 2)))  # moved out of range
    assert rep.broken_edges.tolist() == [[0, 1]] and np.all(np.isfinite(u))


@pytest.mark.parametrize(
    "x, u_hat, msg",
    [
        (np.zeros((2, 2)), np.zeros((3, 2)), "u_hat must have shape"),
        (np.zeros((2, 3)), np.zeros((2, 2)), "x must have shape"),
        (np.array([[0, 0], [np.nan, 1.0]]), np.zeros((2, 2)),
         r"x has a non-finite entry at index \(1, 0\)"),
        (np.array([[0, 0], [1.0, 1.0]]), np.array([[0, np.inf], [0, 0]]),
         r"u_hat has a non-finite entry at index \(0, 1\)"),
    ],
)
@pytest.mark.parametrize("path", ["fast", "python", "unicycle"])
def test_bad_input_raises_named_errors(x, u_hat, msg, path):
    """Shapes are checked in Python; with a fast path the kernel checks that every entry is
    finite and the error still names the first that is not."""
    filt = MLCCSTFilter(Obstacles.empty(), [0, 1],
                        dynamics="unicycle" if path == "unicycle" else None)
    if path == "python":
        filt.fast_path = None
    else:
        assert filt.fast_path is not None
    with pytest.raises(InputError, match=msg):
        filt(x, u_hat, headings=np.zeros(2) if path == "unicycle" else None)
    if filt.fast_path is not None:
        assert filt.fast_path.slow_calls == {}


def test_bad_configuration_is_refused():
    with pytest.raises(InputError, match="every label"):
        MLCCSTFilter(Obstacles.empty(), [0, 2])
    with pytest.raises(ConfigError, match="unknown method"):
        MLCCSTFilter(Obstacles.empty(), [0, 1], method="magic")
    with pytest.raises(ConfigError, match="unknown shield parameter"):
        MLCCSTFilter(Obstacles.empty(), [0, 1], params={"r_com": 1.0})
    with pytest.raises(ConfigError, match="not installed"):
        MLCCSTFilter(Obstacles.empty(), [0, 1], solver="nosuchsolver")
    with pytest.raises(ConfigError, match="gamma \\* dt"):
        MLCCSTFilter(Obstacles.empty(), [0, 1], limits=WorldLimits(dt=0.033), gamma=100.0)
    with pytest.warns(DeprecationWarning, match="world limits"), \
            pytest.raises(ConfigError, match="gamma \\* dt"):
        ShieldParams(gamma=100.0, dt=0.033)  # the 0.2 form still checks the pair
    with pytest.raises(ConfigError, match="speed_limit"):
        ShieldParams(speed_limit="disk")


@pytest.mark.parametrize("solver", ["clarabel", "proxqp", "osqp", "daqp"])
def test_every_installed_solver_gives_the_same_projection(solver):
    if solver == "osqp":
        pytest.importorskip("osqp")  # the solvers extra
    x, u_hat = random_state(np.random.default_rng(3))
    groups = np.zeros(10, dtype=int)
    ref, _ = MLCCSTFilter(OBSTACLES, groups, verify=False)(x, u_hat)
    u, rep = MLCCSTFilter(OBSTACLES, groups, solver=solver, verify=False)(x, u_hat)
    assert rep.status == "optimal"
    np.testing.assert_allclose(u, ref, atol=2e-4)


def test_speed_polygon_is_inside_the_disk():
    s = SpeedSet(0.2, "polygon", 16)
    assert np.all(np.linalg.norm(s.vertices, axis=1) <= 0.2 + 1e-15)
    assert s.offset == pytest.approx(0.2 * np.cos(np.pi / 16))


@pytest.mark.parametrize("angle", [0.1, 0.3, 0.7, 1.2])
def test_only_the_speed_limit_is_not_an_intervention(angle):
    """A full-speed command between two vertices of the speed polygon is only projected onto
    it (what the speed limit alone does): not an intervention, nobody corrected. Before 0.3 the
    reference was the radial scaling, which differs by up to 3e-3 m/s, so every full-speed step
    counted as corrected; a command a safety row changes still is."""
    filt = MLCCSTFilter(Obstacles.empty(), [0, 0])
    d = 0.2 * np.array([np.cos(angle), np.sin(angle)])
    u, rep = filt(np.array([[0.0, 0.0], [0.3, 0.0]]), np.array([d, d]))
    assert rep.rows_kept == 0 and not rep.intervened and not rep.corrected.any()
    assert np.abs(u - d).max() > 5e-4  # it was projected (the polygon is inside the disk)
    u, rep = filt(np.array([[0.0, 0.0], [0.08, 0.0]]), np.array([[0.2, 0.0], [-0.2, 0.0]]))
    assert rep.intervened and rep.corrected.tolist() == [True, True]
    assert rep.info(0, 0)["shield_corrected"] and rep.info()["shield_num_corrected"] == 2


def test_the_replan_keeps_every_subgroup_spanned():
    """A unicycle state of generated map random:6 (N = 40, step 871 of the scripted rollout):
    the first plan's step breaks an edge inside subgroup 3, and the tree re-planned without it
    spans the team only through a cross edge. The filter must keep a tree that spans every
    subgroup it spanned (it kept the re-plan before, and subgroup 3 disconnected)."""
    from pathlib import Path

    from mlccst_env.graph import is_connected, los_edges
    from mlccst_env.scenarios import load_scenario
    from mlccst_env.world import make_dynamics

    d = np.load(Path(__file__).with_name("data") / "hard_states.npz")
    sc = load_scenario(str(d["replan_scenario"]), num_robots=40)
    x, th, u_hat = d["replan_x"], d["replan_th"], d["replan_u"]
    filt = MLCCSTFilter.from_scenario(sc, method="mlccst", dynamics="unicycle")
    u, rep = filt(x, u_hat, headings=th)
    assert rep.spans_team and rep.spans_subgroups.all()
    dyn = make_dynamics("unicycle")
    x1, th1 = dyn.step(x, th, u, sc.dt)
    bodies = dyn.body_centers(x1, th1)
    groups = np.asarray(sc.groups)
    for g in range(sc.num_subgroups):
        members = np.flatnonzero(groups == g)
        e = los_edges(bodies[members], sc.obstacles, sc.limits.r_comm)
        assert is_connected(len(members), e), f"subgroup {g} disconnected"
