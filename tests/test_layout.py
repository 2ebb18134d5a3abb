"""Package layout promises: light imports, lazy Gymnasium registration, one definition of the
action semantics, the deprecated ShieldParams form, and solver failures as results."""

import subprocess
import sys
import warnings

import numpy as np
import pytest

from mlccst_env.errors import ConfigError
from mlccst_env.geometry import Obstacles, box
from mlccst_env.shield import MLCCSTFilter, ShieldParams
from mlccst_env.world import WorldLimits


def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    return out.stdout.strip()


def test_importing_the_filter_loads_no_rl_framework():
    code = ("import sys, mlccst_env.shield, mlccst_env.world, mlccst_env.scenarios\n"
            "print(sorted(m for m in ('gymnasium', 'pettingzoo', 'matplotlib', 'torch',"
            " 'stable_baselines3') if m in sys.modules))")
    assert _python(code) == "[]"


@pytest.mark.parametrize("order", ["mlccst_env first", "gymnasium first"])
def test_gymnasium_ids_are_registered_in_either_import_order(order):
    imports = ("import mlccst_env, gymnasium" if order == "mlccst_env first"
               else "import gymnasium, mlccst_env")
    code = (f"{imports}\n"
            "env = gymnasium.make('mlccst_env/LOSCoordination-v2', num_robots=4, max_cycles=3)\n"
            "print(env.reset(seed=0)[0].shape)")
    assert _python(code) == "(208,)"


def test_centralised_view_never_applies_more_than_u_max():
    import gymnasium

    import mlccst_env  # noqa: F401

    env = gymnasium.make("mlccst_env/LOSCoordination-v2", num_robots=8, max_cycles=20)
    env.reset(seed=0)
    world = env.unwrapped.world
    u_max = env.unwrapped.par.limits.u_max
    rng = np.random.default_rng(0)
    for k in range(20):  # box corners (the old sqrt(2) u_max bug) and random large commands
        a = np.full(16, 1.0) if k == 0 else rng.uniform(-3, 3, 16)
        x0, th0 = world.positions.copy(), world.headings.copy()
        env.step(a.astype(np.float32))
        speed = np.linalg.norm(world.positions - x0, axis=1) / world.dt
        inside = ~np.isclose(world.positions, world.scenario.inner_workspace[0]).any(1) & \
            ~np.isclose(world.positions, world.scenario.inner_workspace[1]).any(1)
        assert np.all(speed[inside] <= u_max * (1 + 1e-9))
        assert th0.shape == world.headings.shape
    # the parallel env and the centralised view apply the same velocity to the same command
    par = mlccst_env.parallel_env(num_robots=8)
    par.reset(seed=0)
    a = rng.uniform(-3, 3, (8, 2))
    joint = par.actions_to_array({f"robot_{i}": a[i] for i in range(8)})
    from mlccst_env.envs.actions import from_array, to_velocity

    np.testing.assert_array_equal(joint, to_velocity(from_array(a.ravel(), 8), u_max))
    assert np.linalg.norm(joint, axis=1).max() <= u_max * (1 + 1e-12)


def test_limits_belong_to_the_world_and_the_old_form_still_works():
    obstacles = Obstacles.from_polygons([box([-0.2, -0.5], [0.2, 0.5])])
    new = MLCCSTFilter(obstacles, [0, 0, 1, 1], limits=WorldLimits(r_comm=0.6))
    assert new.limits.r_comm == 0.6 and "r_comm" not in ShieldParams.field_names()
    with pytest.warns(DeprecationWarning, match="world limits"):
        params = ShieldParams(r_comm=0.6)
    old = MLCCSTFilter(obstacles, [0, 0, 1, 1], params=params)
    assert old.limits == new.limits and old.params == new.params
    with pytest.warns(DeprecationWarning):
        kw = MLCCSTFilter(obstacles, [0, 0, 1, 1], r_comm=0.6)
    assert kw.limits == new.limits
    x = np.array([[-0.5, 0.0], [-0.5, 0.3], [0.5, 0.0], [0.5, 0.3]])
    x[1, 0], x[3, 0] = -0.45, 0.45
    u_hat = np.array([[0.1, 0.0], [0.0, 0.1], [-0.1, 0.0], [0.0, -0.1]])
    np.testing.assert_array_equal(old(x, u_hat)[0], new(x, u_hat)[0])
    with pytest.raises(AttributeError, match="world limit"):
        ShieldParams().r_comm  # noqa: B018
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        with pytest.raises(ConfigError, match="given twice"):
            MLCCSTFilter(obstacles, [0, 0, 1, 1], params=ShieldParams(r_comm=0.7),
                         limits=WorldLimits(r_comm=0.6))
    with pytest.raises(ConfigError, match="gamma \\* dt"):
        MLCCSTFilter(obstacles, [0, 0, 1, 1], gamma=40.0)  # default dt = 0.033


def test_from_scenario_uses_the_scenarios_limits():
    from mlccst_env.scenarios import load_scenario

    sc = load_scenario("paper", num_robots=8, r_comm=0.55)
    filt = MLCCSTFilter.from_scenario(sc, method="fixed", gamma=5.0)
    assert filt.limits is sc.limits and filt.params.gamma == 5.0 and filt.method == "fixed"
    assert filt.workspace is not None and filt.n == 8


@pytest.mark.parametrize("fault", ["raise", "none", "short", "nan"])
def test_a_failing_backend_is_a_result_not_an_exception(monkeypatch, fault):
    from mlccst_env.shield.qp import backends
    from mlccst_env.shield.qp.results import QPSolution

    def broken(P, q, G, h, lb, ub, solver, initvals):
        if fault == "raise":
            raise RuntimeError("segfault-ish")
        if fault == "none":
            return QPSolution(None, "failed", "daqp: returned no result")
        x = np.full(len(q) - 1 if fault == "short" else len(q), 0.0)
        if fault == "nan":
            x[0] = np.nan
        return QPSolution(x, "solved")

    def broken_raw(H, q, A, bupper, blower):  # the working-set path's direct daqp call
        return broken(H, q, A, bupper, None, blower, "daqp", None)

    monkeypatch.setattr(backends, "_backend", broken)
    monkeypatch.setattr(backends, "_daqp_raw", broken_raw)
    sol = backends.solve_qp(np.eye(4), np.zeros(4), None, None, None, None, "daqp")
    assert sol.status == "failed" and sol.x is None and sol.message
    z = np.zeros((0, 4))
    sol = backends.solve_daqp_bounds(np.eye(4), np.zeros(4), z, np.ones(4), -np.ones(4))
    assert sol.status == "failed" and sol.x is None and sol.message
    filt = MLCCSTFilter(Obstacles.empty(), [0, 0])  # two robots about to collide: QP needed
    filt.fast_path = None  # the Python path's backends (the fast path calls daqp's C function)
    u, rep = filt(np.array([[0.0, 0.0], [0.05, 0.0]]), np.array([[0.2, 0.0], [-0.2, 0.0]]))
    assert rep.status == "zero" and np.all(u == 0) and "failed" in rep.message


def _import_graph():
    """Static graph of intra-package imports (module and function level, not TYPE_CHECKING)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "mlccst_env"
    modules = {}
    for path in root.rglob("*.py"):
        rel = path.relative_to(root.parent).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        modules[".".join(parts)] = (path, is_pkg)

    def resolve(name):  # a module name, or its parent when it names an attribute
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name

    graph = {}
    for name, (path, is_pkg) in modules.items():
        tree = ast.parse(path.read_text())
        skip = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                skip |= {id(n) for n in ast.walk(node)}
        package = name if is_pkg else name.rpartition(".")[0]
        targets = set()
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.ImportFrom):
                base = package
                for _ in range(node.level - 1):
                    base = base.rpartition(".")[0]
                mod = (f"{base}.{node.module}" if node.module else base) if node.level \
                    else (node.module or "")
                for alias in node.names:
                    targets.add(resolve(f"{mod}.{alias.name}"))
            elif isinstance(node, ast.Import):
                targets |= {resolve(a.name) for a in node.names}
        own = {name.rsplit(".", k)[0] for k in range(name.count(".") + 1)}
        edges = set()
        for t in targets:
            # importing a.b.c runs a and a.b first, unless the importer is already inside them
            while t and t.startswith("mlccst_env") and t not in own:
                edges.add(t)
                t = t.rpartition(".")[0]
        graph[name] = edges
    return graph


def test_the_package_has_no_import_cycle():
    graph = _import_graph()
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert cycles == []


def _code_lines(path) -> int:
    """Lines of ``path`` that hold code: not blank, not only a comment, not in a docstring."""
    import ast
    import io
    import tokenize

    src = path.read_text(encoding="utf-8")
    docs: set[int] = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            first = node.body[0] if node.body else None
            if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                    and isinstance(first.value.value, str)):
                docs.update(range(first.lineno, first.end_lineno + 1))
    skip = (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
            tokenize.ENDMARKER)
    lines = {n for tok in tokenize.generate_tokens(io.StringIO(src).readline)
             if tok.type not in skip for n in range(tok.start[0], tok.end[0] + 1)}
    return len(lines - docs)


def test_no_module_passes_400_code_lines():
    """STYLE.md: modules stay small (one job each); the map generator was 411."""
    from pathlib import Path

    import mlccst_env

    root = Path(mlccst_env.__file__).parent
    big = {str(p.relative_to(root)): n for p in sorted(root.rglob("*.py"))
           if (n := _code_lines(p)) > 400}
    assert big == {}
    assert _code_lines(root / "scenarios" / "layout.py") > 100  # the counter counts code
