"""The modules that decide a trajectory use only processor-independent arithmetic
(heapflow.fixedmath, docs/dem.md "Reproducibility"): a scan of their source for the calls
whose last bits follow the processor, and a check that the scan finds them.

What is flagged, in the engine (dem/, engines/), the scene (heap/), the feed and the LAMMPS
feed plan:

* numpy transcendental ufuncs (``np.exp``, ``np.log``, ``np.sin``, ``np.power``, ``np.cbrt``
  ...): SVML on AVX-512 processors, other code elsewhere;
* numpy reductions handed to SIMD or BLAS kernels (``np.dot``, ``np.einsum``, ``np.matmul``,
  ``np.linalg.*``, the ``@`` operator);
* ``math`` transcendentals (``math.log``, ``math.tan`` ...): the C library's, which picks an
  FMA or a plain variant by processor; constants come from ``fixedmath`` instead;
* ``x ** p`` with p anything but the literal 2 (numpy squares exactly; other powers call
  pow), except integer literals on both sides (``2**31``).
"""

import ast
from pathlib import Path

import pytest

import heapflow

PACKAGE = Path(heapflow.__file__).parent
TRAJECTORY_SOURCES = [
    *sorted((PACKAGE / "dem").glob("*.py")),
    *sorted((PACKAGE / "engines").glob("*.py")),
    *sorted((PACKAGE / "heap").glob("*.py")),
    PACKAGE / "feed.py",
    PACKAGE / "backends" / "lammps_feed.py",
]

NUMPY_FLAGGED = {
    "exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "sin", "cos", "tan",
    "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh", "tanh", "arcsinh", "arccosh",
    "arctanh", "power", "float_power", "cbrt", "hypot", "deg2rad", "rad2deg", "radians",
    "degrees", "dot", "vdot", "inner", "einsum", "matmul", "tensordot", "linalg",
}
MATH_FLAGGED = {
    "exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "sin", "cos", "tan", "asin",
    "acos", "atan", "atan2", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh", "pow",
    "cbrt", "erf", "erfc", "gamma", "lgamma", "hypot", "dist",
}


def offences(source: str, name: str = "<src>") -> list[str]:
    """One line per processor-dependent operation found in ``source``."""
    tree = ast.parse(source)
    found = []
    for node in ast.walk(tree):
        where = f"{name}:{getattr(node, 'lineno', '?')}"
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            mod, attr = node.value.id, node.attr
            if mod in ("np", "numpy") and attr in NUMPY_FLAGGED:
                found.append(f"{where}: {mod}.{attr}")
            elif mod == "math" and attr in MATH_FLAGGED:
                found.append(f"{where}: math.{attr}")
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
            found.append(f"{where}: the @ operator")
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            exp, base = node.right, node.left
            if isinstance(exp, ast.Constant) and type(exp.value) is int:
                if exp.value == 2:
                    continue
                if isinstance(base, ast.Constant) and type(base.value) is int:
                    continue
            found.append(f"{where}: ** {ast.unparse(exp)}")
    return found


@pytest.mark.parametrize("path", TRAJECTORY_SOURCES,
                         ids=lambda p: p.relative_to(PACKAGE).as_posix())
def test_trajectory_modules_use_only_processor_independent_arithmetic(path):
    bad = offences(path.read_text(), path.relative_to(PACKAGE).as_posix())
    assert not bad, "processor-dependent arithmetic (use heapflow.fixedmath):\n" + "\n".join(bad)


def test_the_scan_finds_each_kind_of_offence():
    src = """
import math
import numpy as np
a = np.exp(x) + np.linalg.norm(v, axis=1) + np.einsum("ij,ij->i", v, v)
b = math.log(e) + math.tan(t) + p @ q + r ** 3 + u ** (1.0 / 3.0) + w ** k
ok = math.sqrt(y) + np.sqrt(z) + s ** 2 + 2 ** 31 + math.pi + np.floor(z)
"""
    found = offences(src)
    kinds = [f.split(": ", 1)[1] for f in found]
    assert kinds.count("the @ operator") == 1
    for k in ("np.exp", "np.linalg", "np.einsum", "math.log", "math.tan", "** 3",
              "** 1.0 / 3.0", "** k"):
        assert k in kinds, k
    assert len(found) == 9  # nothing on the last line
