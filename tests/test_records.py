"""The kernels' named records (`physics.records.Record`): one list of field names, floats coerced once, the same
numbers by name in both kernel copies."""

from __future__ import annotations

import math
import os
import pickle

import numpy as np
import pytest

from absorber_ros.control import _kernel as py
from absorber_ros.physics.records import Record, view_k


def test_a_record_coerces_once_and_reads_by_name_in_both_copies() -> None:
    R = Record("TestRecord", "a b v:3 c")
    assert R.fields == ("a", "b", "v", "c") and R.size == 6 and R.offsets == {"a": 0, "b": 1, "v": 2, "c": 5}
    arr = R.new(False, a=1, b=np.float32(2.5), v=(1, 2, 3), c=True)
    obj = R.new(True, a=1, b=np.float32(2.5), v=(1, 2, 3), c=True)
    assert arr.dtype == np.float64 and arr.tolist() == [1.0, 2.5, 1.0, 2.0, 3.0, 1.0]
    assert all(type(x) is float for x in (obj.a, obj.b, obj.c, *obj.v)) and list(obj) == arr.tolist()
    f = R.fields_of(arr)
    f["b"] = -4.0
    f["v"][1] = 9.0
    assert arr[1] == -4.0 and arr[3] == 9.0, "the fields are a view of the array"
    assert view_k(obj, R.dtype) is obj
    back = R.convert(R.convert(arr, True), False)
    assert back.tolist() == arr.tolist() and R.convert(arr, False) is arr
    again = pickle.loads(pickle.dumps(obj))
    assert type(again) is R.plain and list(again) == list(obj)


@pytest.mark.parametrize("bad,match", [({"d": 1.0}, "no field d"), ((1.0, 2.0), "2 values for its 6 floats")])
def test_a_record_refuses_what_it_does_not_hold(bad: object, match: str) -> None:
    R = Record("TestRecord2", "a b v:3 c")
    with pytest.raises(ValueError, match=match):
        R.new(False, bad) if isinstance(bad, tuple) else R.new(False, **bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="not a new identifier"):
        Record("TestRecord3", "a a")
    with pytest.raises(ValueError):
        R.new(True, a="x")


def test_the_compiled_copy_reads_the_records_by_name() -> None:
    """The filter state, written by the compiled kernel through its names, reads back through the same names in
    Python; the span state's flat indices (what the run loop fills) are its fields' offsets."""
    from absorber_ros.control import kernel as kmod

    K = kmod._load_jit()
    if K is None:
        pytest.skip(f"compiled kernel unavailable ({kmod.jit_status()})")
    S = py.FILTER.new(False, nmov=py.REFINE_STEPS - 1, suma=100.0, v=4.0)
    K.refine_k(S, 20.0, 1e-4)
    f = py.FILTER.fields_of(S)
    assert f["nmov"] == py.REFINE_STEPS and math.isclose(f["von"], 4.0 - 120.0 * 1e-4)
    plain = py.FILTER.new(True, nmov=py.REFINE_STEPS - 1, suma=100.0, v=4.0)
    py.refine_k(plain, 20.0, 1e-4)
    assert list(plain) == S.tolist()
    assert (py.L_K, py.L_M, py.L_ROW, py.L_G, py.L_POSTK, py.L_SIZE) == (0, 2, 8, 35, 47, 48)


def test_the_plain_copy_reads_a_constant_record_as_python_floats_once_per_array() -> None:
    """The plant's parameters (a constant record, `PLANT`) in the plain-Python copy: one snapshot per array, Python
    floats (quicker than NumPy scalars); a changed copy of the array is read anew."""
    from absorber_ros.physics import _kernel as pk
    from absorber_ros.physics import kernel as pkm
    from absorber_ros.scenario_file import load_scenario

    P = pkm.pack(load_scenario("default"))
    a, b = pk.params_k(P), pk.params_k(P)
    assert a is b and type(a.R) is float and a.R == P[pk.PLANT.offsets["R"]]
    Q = pkm.unrefined(P)
    assert pk.params_k(Q).split == 1.0 and pk.params_k(P).split == float(pkm.FINE_SPLIT)
    st = np.array([1e-6, 5.0, 0.0])
    v = view_k(st, pk.STATE.dtype)
    v.mass = 6.0
    assert st[1] == 6.0, "a record the kernels write is a view in the plain copy too"


KERNEL_MODULES = ("absorber_ros/control/_kernel.py", "absorber_ros/control/_clock_jit.py",
                  "absorber_ros/physics/_kernel.py", "absorber_ros/physics/_closed_valve.py",
                  "absorber_ros/passive_run.py")
"""The kernels' sources (each compiled by numba and run as plain Python) and the passive run's driver of them."""
MAX_POSITIONAL = 12
"""Issue 29: the most positional parameters a kernel function takes (arguments that travel together go as one
record or tuple, not as `*args`)."""


def kernel_signatures() -> list[tuple[str, int, bool]]:
    """Every function the kernel modules define: (module:name, its positional parameters, whether it takes *args),
    read from the source with `ast` (nothing imported, nothing compiled)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    out = []
    for rel in KERNEL_MODULES:
        for node in ast.walk(ast.parse((root / rel).read_text(), rel)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                a = node.args
                out.append((f"{rel}:{node.name}", len(a.posonlyargs) + len(a.args), a.vararg is not None))
    return out


def test_no_kernel_function_takes_more_than_twelve_positional_parameters() -> None:
    sigs = kernel_signatures()
    assert len(sigs) > 80, "the kernel modules' functions were not found"
    over = [(name, n) for name, n, _ in sigs if n > MAX_POSITIONAL]
    assert not over, f"kernel functions over {MAX_POSITIONAL} positional parameters: {over}"
    assert not [name for name, _, star in sigs if star], "a kernel function takes *args"


def unchecked_calls() -> tuple[dict[str, type], list[tuple[str, str, list[str], int]]]:
    """The package's unchecked constructors (module-level names bound to `unchecked_constructor(Cls)`, by name)
    and every call of one in the package and the tests: (where, constructor, keywords named, positional count),
    read from the sources with `ast`."""
    import ast
    import importlib
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    sources = [p for d in ("absorber_ros", "tests", "benchmarks") for p in sorted((root / d).rglob("*.py"))]
    trees = {p: ast.parse(p.read_text(), str(p)) for p in sources}
    makers: dict[str, type] = {}
    for p, tree in trees.items():
        if "absorber_ros" not in p.parts:
            continue
        mod = importlib.import_module(".".join(p.relative_to(root).with_suffix("").parts))
        for node in tree.body:
            if not isinstance(node, ast.Assign):
                continue
            targets = node.targets[0].elts if isinstance(node.targets[0], ast.Tuple) else [node.targets[0]]
            values = node.value.elts if isinstance(node.value, ast.Tuple) else [node.value]
            for tgt, val in zip(targets, values if len(values) == len(targets) else [], strict=False):
                if (isinstance(val, ast.Call) and isinstance(val.func, ast.Name)
                        and val.func.id == "unchecked_constructor" and isinstance(tgt, ast.Name)):
                    makers[tgt.id] = getattr(mod, val.args[0].id)  # type: ignore[attr-defined]
    calls = []
    for p, tree in trees.items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                name = node.func.id if isinstance(node.func, ast.Name) else ""
                if name in makers:
                    calls.append((f"{p.relative_to(root)}:{node.lineno}", name,
                                  [k.arg or "**" for k in node.keywords], len(node.args)))
    return makers, calls


def test_every_unchecked_construction_names_each_field_once() -> None:
    """`physics.plant.unchecked_constructor` checks nothing at run time: a field left out would surface as an
    AttributeError wherever it is first read, a misspelt one as a field the dataclass does not have."""
    from dataclasses import fields

    makers, calls = unchecked_calls()
    assert {"new_sample", "step_command", "_truth", "_state", "_result"} <= set(makers), makers
    assert len(calls) >= 8, calls
    bad = [(where, name, sorted(set(kw) ^ {f.name for f in fields(makers[name])}), npos)  # type: ignore[arg-type]
           for where, name, kw, npos in calls
           if npos or len(kw) != len(set(kw)) or set(kw) != {f.name for f in fields(makers[name])}]  # type: ignore[arg-type]
    assert not bad, f"unchecked constructions that do not name each field once (where, maker, off, positional): {bad}"


def test_the_package_generates_no_code() -> None:
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent / "absorber_ros"
    found = [f"{p.relative_to(root)}:{n.lineno}" for p in sorted(root.rglob("*.py"))
             for n in ast.walk(ast.parse(p.read_text())) if isinstance(n, ast.Call)
             and isinstance(n.func, ast.Name) and n.func.id in ("exec", "eval", "compile")]
    assert not found, f"exec/eval/compile in the package: {found}"


SCIPY_PROBE = """
import sys
from absorber_ros.control import kernel
from absorber_ros.physics import Plant
from absorber_ros.scenario_file import load_scenario

s = load_scenario("default")
Plant(s).warm_up()
kernel.warm_up((s, "assumed_kinematics"))
print(kernel.kernel() is not kernel.py, "scipy" in sys.modules, len(sys.meta_path))
import numba
import numpy as np

print(numba.njit(lambda a, b: np.dot(a, b))(np.ones(3), np.ones(3)), "scipy.linalg" in sys.modules)
"""


def test_loading_the_kernels_imports_no_scipy_and_leaves_numba_whole() -> None:
    """`records.import_numba`: a process that loads the plant's and a controller's kernels imports no SciPy (numba's
    BLAS probe, 0.3 s of every node's start), leaves no finder behind, and a user's njit ``np.dot`` still compiles."""
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "ABSORBER_JIT"}
    plain = subprocess.run([sys.executable, "-c", "import sys; print(len(sys.meta_path))"], capture_output=True,
                           text=True, env=env, check=True).stdout.split()
    r = subprocess.run([sys.executable, "-c", SCIPY_PROBE], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    first, second = r.stdout.strip().splitlines()[-2:]
    assert first.split() == ["True", "False", plain[0]], (first, plain)
    assert second.split() == ["3.0", "True"], second
