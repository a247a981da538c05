"""The registry of verification problems (pyexp.verification.registry): well-formed records,
figures the functions really return, and no public study left unregistered and unexplained.

The slow problems are not run here: that a figure is returned is read from the source (the keys
of the dicts the function's return statements build), and only the quickest problem is run."""

import ast
import inspect
import textwrap
from functools import partial

import pytest

from pyexp import verification
from pyexp.verification import problems, registry, report, studies
from pyexp.verification.registry import HELPERS, PROBLEMS, Problem

SUBMODULES = (problems, studies, registry, report)

#: every public name of pyexp/verification.py before it became a package
NAMES_BEFORE_THE_SPLIT = (
    "NO_GRAVITY", "elastic_wave_speed", "rigid_rotation", "energy_oscillation", "random_cube",
    "momentum_budget", "run_all", "write_report", "soft_basalt", "kepler_separation",
    "kepler_orbit", "hydrostatic_sphere", "gravity_subcycling_study", "pulled_block",
    "strain_rate_dependence", "strain_rate_study", "block_on_slope", "column_collapse",
    "approach_damage", "cohesion_sensitivity", "LATE_PHASE_CONDITIONS", "late_phase_comparison",
    "schemes_to_study_end", "gravity_eta_study", "PROBLEMS")


def _unwrap(function):
    """The function a problem calls, and the arguments a partial fixes."""
    if isinstance(function, partial):
        return function.func, function.args, function.keywords
    return function, (), {}


def _returned_keys(function, depth=0) -> set:
    """Keys of the dicts that ``function``'s return statements build: the string keys of dict
    literals and the keywords of dict(...) calls; a returned call of another function of the
    package adds that function's keys."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    keys = set()
    for node in ast.walk(tree.body[0]):
        if not isinstance(node, ast.Return) or node.value is None:
            continue
        value = node.value
        if isinstance(value, ast.Dict):
            keys |= {k.value for k in value.keys if isinstance(k, ast.Constant)}
        elif isinstance(value, ast.Call) and isinstance(value.func, ast.Name):
            if value.func.id == "dict":
                keys |= {k.arg for k in value.keywords if k.arg}
            elif depth < 3:
                callee = function.__globals__.get(value.func.id)
                if callable(callee) and getattr(callee, "__module__", "").startswith("pyexp."):
                    keys |= _returned_keys(callee, depth + 1)
    return keys


def _public_functions() -> dict:
    """name -> function for every public function defined in a submodule of the package."""
    found = {}
    for module in SUBMODULES:
        for name, obj in vars(module).items():
            if (not name.startswith("_") and inspect.isfunction(obj)
                    and obj.__module__ == module.__name__):
                found[name] = obj
    return found


def _registered_functions() -> tuple:
    """Names of the public functions the problems run: those that are a problem's function
    (directly or through a partial), and those that a private wrapper of a problem calls."""
    public = _public_functions()
    direct, wrapped = set(), set()
    for problem in PROBLEMS.values():
        function = _unwrap(problem.function)[0]
        if not function.__name__.startswith("_"):
            direct.add(function.__name__)
            continue
        tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
        wrapped |= {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and n.id in public}
    return direct, wrapped


def test_every_record_is_a_well_typed_problem_under_its_own_name():
    assert len(PROBLEMS) >= 17
    for name, problem in PROBLEMS.items():
        assert isinstance(problem, Problem)
        assert problem.name == name and name.isidentifier()
        assert callable(problem.function)
        assert isinstance(problem.figure, str) and problem.figure
        assert isinstance(problem.bound, float) and problem.bound > 0
        assert isinstance(problem.description, str) and problem.description
        assert isinstance(problem.slow, bool)


def test_names_are_unique_and_the_registry_is_read_only():
    names = [p.name for p in PROBLEMS.values()]
    assert len(names) == len(set(names))
    with pytest.raises(ValueError, match="twice"):
        registry._registry(PROBLEMS["momentum"], PROBLEMS["momentum"])
    with pytest.raises(TypeError):
        PROBLEMS["another"] = PROBLEMS["momentum"]
    with pytest.raises(AttributeError):
        PROBLEMS["momentum"].bound = 1.0


def test_a_malformed_record_is_refused():
    good = dict(name="x", function=dict, figure="f", bound=1.0, description="d", slow=False)
    Problem(**good)
    for field, bad in (("name", "not a name"), ("function", 3), ("figure", ""),
                       ("bound", 0.0), ("bound", True), ("description", ""), ("slow", 1)):
        with pytest.raises((TypeError, ValueError)):
            Problem(**dict(good, **{field: bad}))


def test_every_function_runs_without_arguments():
    for problem in PROBLEMS.values():
        function, args, keywords = _unwrap(problem.function)
        inspect.signature(function).bind(*args, **keywords)   # the rest have defaults


def test_every_checked_figure_is_a_key_its_function_returns():
    for problem in PROBLEMS.values():
        function = _unwrap(problem.function)[0]
        assert problem.figure in _returned_keys(function), problem.name


def test_the_quickest_problem_returns_its_figure_when_run():
    result = report.run_all(names=["momentum"], echo=lambda *_: None)["momentum"]
    assert result["checked"] == "force_rel" and result["passed"]
    assert result["bound"] == PROBLEMS["momentum"].bound


def test_every_public_function_is_registered_or_a_listed_helper():
    public = set(_public_functions())
    direct, wrapped = _registered_functions()
    unexplained = public - direct - wrapped - set(HELPERS)
    assert not unexplained, f"register these or list them in registry.HELPERS: {unexplained}"
    assert set(HELPERS) <= public, "HELPERS lists a function that does not exist"
    assert not set(HELPERS) & direct, "HELPERS lists a registered function"


def test_cohesion_sensitivity_is_registered_as_a_slow_problem():
    problem = PROBLEMS["cohesion"]
    assert problem.slow and problem.function is studies.cohesion_outcome_changes
    assert problem.bound == studies.COHESION_MASS_TOLERANCE == 0.05


def test_cohesion_figures_are_changes_against_the_first_cohesion(monkeypatch):
    def rows(m, b, c, shape="elongated"):
        return [dict(cohesion_pa=y0, m_lr_ratio=mi, b_a=bi, c_a=ci, shape_class=s)
                for y0, mi, bi, ci, s in zip((10e6, 1e6, 0.0), m, b, c, shape)]

    measured = rows((1.910, 1.924, 1.932), (0.24, 0.28, 0.28), (0.16, 0.25, 0.22),
                    ("elongated",) * 3)
    monkeypatch.setattr(studies, "cohesion_sensitivity", lambda **_: measured)
    fig = studies.cohesion_outcome_changes()
    assert fig["max_m_lr_rel_change"] == pytest.approx(0.022 / 1.910)
    assert fig["max_b_a_change"] == pytest.approx(0.04)
    assert fig["max_c_a_change"] == pytest.approx(0.09)
    assert fig["same_class"] and PROBLEMS["cohesion"].passed(fig["max_m_lr_rel_change"])

    flipped = rows((1.910, 1.911, 1.912), (0.24, 0.24, 0.24), (0.16, 0.16, 0.16),
                   ("elongated", "elongated", "bilobed"))
    monkeypatch.setattr(studies, "cohesion_sensitivity", lambda **_: flipped)
    fig = studies.cohesion_outcome_changes()
    assert not fig["same_class"] and fig["max_m_lr_rel_change"] == float("inf")
    assert not PROBLEMS["cohesion"].passed(fig["max_m_lr_rel_change"])


def test_the_package_re_exports_every_public_name():
    for name in NAMES_BEFORE_THE_SPLIT:
        assert hasattr(verification, name), name
    for module in SUBMODULES:
        assert set(module.__all__) <= set(verification.__all__), module.__name__
        for name in module.__all__:
            assert getattr(verification, name) is getattr(module, name)
    assert set(_public_functions()) <= set(verification.__all__)
