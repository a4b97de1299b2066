"""The structure check of .ci/check_structure.py on small synthetic packages."""

import importlib.util
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / ".ci" / "check_structure.py"


@pytest.fixture(scope="module")
def checker():
    spec = importlib.util.spec_from_file_location("check_structure", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look the module up while the class is built
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(spec.name, None)


def write(root: Path, rel: str, text: str) -> Path:
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text))
    return path


@pytest.fixture
def pkg(tmp_path):
    """src/pkg with subpackages a and b, each with a module holding private names."""
    src = tmp_path / "src"
    for rel in ("pkg/__init__.py", "pkg/a/__init__.py", "pkg/b/__init__.py"):
        write(src, rel, "")
    write(src, "pkg/a/helpers.py", "_secret = 1\npublic = 2\n")
    write(src, "pkg/b/tools.py", "_hidden = 3\n")
    return src


def offences(checker, path: Path, **kw) -> list[str]:
    kw.setdefault("max_lines", 120)
    kw.setdefault("max_params", 15)
    return [o.message for o in checker.check_file(path, str(path), **kw)]


def run_script(*args, cwd=None):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=60)


def test_long_function_is_flagged_at_its_def_line(checker, pkg):
    body = "\n".join(f"    x{i} = {i}" for i in range(120))
    # 1 def line + 120 body lines + 1 return = 122 lines; a 120-line one passes
    path = write(pkg, "pkg/a/long.py", f"@staticmethod\ndef long_one():\n{body}\n    return 0\n\n"
                 "def short_one():\n" + "\n".join(f"    y{i} = {i}" for i in range(119)) + "\n")
    out = checker.check_file(path, "long.py", max_lines=120, max_params=15)
    assert [str(o) for o in out] == ["long.py:2: function long_one is 122 lines long (max 120)"]


def test_long_method_and_limit_option(checker, pkg):
    path = write(pkg, "pkg/a/meth.py", """\
        class C:
            def m(self):
                a = 1
                b = 2
                return a + b
        """)
    assert offences(checker, path) == []
    assert offences(checker, path, max_lines=3) == ["function C.m is 4 lines long (max 3)"]


def test_too_many_parameters(checker, pkg):
    many = ", ".join(f"p{i}" for i in range(13))
    path = write(pkg, "pkg/a/params.py", f"""\
        def fifteen({many}, *args, **kwargs):
            pass

        def sixteen({many}, *args, k, **kwargs):
            pass

        class C:
            def method(self, {many}, *args, **kwargs):
                pass

            @classmethod
            def cm(cls, {many}, q, r, s):
                pass

        def posonly(a, b, /, {many}):
            pass

        def posonly16(a, b, /, {many}, *, c):
            pass
        """)
    assert offences(checker, path) == [
        "function sixteen has 16 parameters (max 15)",
        "function C.cm has 16 parameters (max 15)",
        "function posonly16 has 16 parameters (max 15)",
    ]


def test_cli_command_functions_are_exempt_from_the_parameter_limit(checker, pkg):
    many = ", ".join(f"p{i}" for i in range(20))
    path = write(pkg, "pkg/a/cli.py", f"""\
        def register(app):
            @app.command("surface")
            def surface_cmd({many}):
                pass

            @decorate
            def helper({many}):
                pass
        """)
    assert offences(checker, path) == ["function register.helper has 20 parameters (max 15)"]


def test_cross_package_private_imports_are_flagged(checker, pkg):
    path = write(pkg, "pkg/b/user.py", """\
        from ..a.helpers import _secret
        from pkg.a.helpers import _secret as s2, public
        from pkg.a import helpers
        import pkg.a._internal
        import pkg.a.helpers as hh


        def f():
            from .. import _top
            return helpers._secret + hh._secret + helpers.public + _top
        """)
    assert offences(checker, path) == [
        "private name _secret imported from another package (pkg.a.helpers)",
        "private name _secret imported from another package (pkg.a.helpers)",
        "private module pkg.a._internal imported from another package (pkg.a)",
        "private name _top imported from another package (pkg)",
        "private attribute helpers._secret of another package (pkg.a.helpers)",
        "private attribute hh._secret of another package (pkg.a.helpers)",
    ]


def test_same_package_private_imports_are_allowed(checker, pkg):
    path = write(pkg, "pkg/b/user.py", """\
        from .tools import _hidden
        from pkg.b.tools import _hidden as h2
        from . import tools, _sibling
        import pkg.b._private_mod
        import time as _time
        from ..a.helpers import public as _alias
        import pkg.b.tools as tt


        def f(obj):
            return tools._hidden + tt._hidden + obj._anything + _time.time() + _alias
        """)
    assert offences(checker, path) == []
    # the package's own __init__ belongs to the same package as its modules
    init = write(pkg, "pkg/b/__init__.py", "from .tools import _hidden\nfrom . import _x\n")
    assert offences(checker, init) == []


def test_script_reports_offences_and_exit_status(pkg):
    many = ", ".join(f"p{i}" for i in range(16))
    write(pkg, "pkg/a/bad.py", f"from ..b.tools import _hidden\n\n\ndef wide({many}):\n    pass\n")
    write(pkg, "pkg/b/fine.py", "from .tools import _hidden\n")
    res = run_script(pkg, cwd=pkg.parent)
    assert res.returncode == 1, res.stderr
    lines = res.stdout.splitlines()
    bad = str(Path("src/pkg/a/bad.py"))
    assert lines == [
        f"{bad}:1: private name _hidden imported from another package (pkg.b.tools)",
        f"{bad}:4: function wide has 16 parameters (max 15)",
    ]
    res = run_script("--max-params", "16", pkg / "pkg" / "b", cwd=pkg.parent)
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.strip() == "structure check: OK (3 files)"


def test_script_on_clean_tree_says_ok(tmp_path):
    write(tmp_path, "mod.py", "def f(a, b):\n    return a + b\n")
    res = run_script("--max-lines", "120", "--max-params", "15", tmp_path)
    assert res.returncode == 0
    assert res.stdout.strip() == "structure check: OK (1 files)"


@pytest.fixture
def heap_pkg(tmp_path):
    """A miniature heapflow package: dem (engine layer), heap (scene), io (shared)."""
    src = tmp_path / "src"
    for rel in ("heapflow/__init__.py", "heapflow/dem/__init__.py", "heapflow/heap/__init__.py",
                "heapflow/io/__init__.py"):
        write(src, rel, "")
    write(src, "heapflow/heap/scene.py", "from ..dem import kernels\n")
    write(src, "heapflow/dem/kernels.py", "x = 1\n")
    return src


def test_an_upward_import_fails_and_a_downward_one_passes(heap_pkg):
    ok = run_script(heap_pkg)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    write(heap_pkg, "heapflow/dem/walls.py", "from ..heap.scene import x\n")
    bad = run_script(heap_pkg)
    assert bad.returncode == 1
    assert ("heapflow.dem.walls (layer engine) imports heapflow.heap.scene (layer scene, "
            "higher)") in bad.stdout
    assert "walls.py:1:" in bad.stdout


def test_an_import_in_a_function_that_hides_a_circle_fails(heap_pkg):
    write(heap_pkg, "heapflow/io/store.py", "from . import lock\n")
    write(heap_pkg, "heapflow/io/lock.py", "def f():\n    from . import store\n    return store\n")
    bad = run_script(heap_pkg)
    assert bad.returncode == 1
    assert "the import of heapflow.io.store inside a function hides a circle" in bad.stdout
    # the same function-level import without the circle is fine
    write(heap_pkg, "heapflow/io/store.py", "y = 2\n")
    assert run_script(heap_pkg).returncode == 0


def test_a_module_over_800_lines_and_a_class_over_400_fail(heap_pkg):
    write(heap_pkg, "heapflow/io/big.py", "\n".join(f"v{i} = {i}" for i in range(801)) + "\n")
    body = "\n".join(f"    a{i} = {i}" for i in range(400))
    write(heap_pkg, "heapflow/io/cls.py", f"class Big:\n{body}\n")
    out = run_script(heap_pkg).stdout
    assert "module heapflow.io.big is 801 lines (max 800)" in out
    assert "class heapflow.io.cls.Big is 401 lines (max 400)" in out


def test_the_real_package_passes_and_its_known_offences_are_real(checker):
    """Every listed exception still exists (a fixed one must leave the list)."""
    files = checker.python_files([SCRIPT.parent.parent / "src"])
    saved = (dict(checker.KNOWN_UPWARD), dict(checker.KNOWN_CIRCLES), dict(checker.KNOWN_LARGE))
    assert checker.check_layers(files) == []
    try:
        checker.KNOWN_UPWARD.clear()
        checker.KNOWN_CIRCLES.clear()
        checker.KNOWN_LARGE.clear()
        text = "\n".join(map(str, checker.check_layers(files)))
    finally:
        for d, old in zip((checker.KNOWN_UPWARD, checker.KNOWN_CIRCLES, checker.KNOWN_LARGE),
                          saved, strict=True):
            d.clear()
            d.update(old)
    for importer, imported in saved[0]:
        assert f"{importer} (layer" in text and f"imports {imported}" in text, importer
    for importer, imported in saved[1]:
        assert f"import of {imported} inside a function hides a circle: {imported} imports " \
               f"{importer}" in text, importer
    for name in saved[2]:
        assert f" {name} is " in text, name
