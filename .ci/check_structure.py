#!/usr/bin/env python3
"""Structure check for the package sources (standard library only).

Fails (exit status 1, one line per offence) when, in any ``.py`` file under the
scanned paths (default: ``src`` of the repository):

* a function or method is longer than ``--max-lines`` lines (default 120),
  counted from its ``def`` line to its last line (``end_lineno - lineno + 1``);
* a function or method has more than ``--max-params`` parameters (default 15):
  positional, keyword-only, ``*args`` and ``**kwargs`` count one each, a first
  parameter called ``self`` or ``cls`` does not count; a CLI command function
  (decorated ``@app.command(...)``) is exempt, its parameters being its options;
* a module imports a private name (one leading underscore, not a dunder) from
  another package: ``from ..other.mod import _x``, ``from pkg.other import _x``,
  ``import pkg.other._y``.  Relative imports are resolved to absolute module
  names first; a private name from a module of the same package (the same
  directory) is allowed;
* (best effort) a module reads a private attribute of a module or object it
  imported from another package: ``import pkg.other.mod as m; m._x`` or
  ``from pkg.other import mod; mod._x``;
* across the files of the ``heapflow`` package (docs/architecture.md, "Layers", written
  here as :data:`LAYERS`): a module imports a module of a higher layer; an import inside
  a function closes a circle of imports (the module it names imports, directly or not,
  the importing module: the import is in the function only to hide the circle); a module
  is longer than ``MAX_MODULE_LINES`` or a class than ``MAX_CLASS_LINES``. The offences
  that the code had when the rules came in are listed, each with its reason
  (:data:`KNOWN_UPWARD`, :data:`KNOWN_CIRCLES`, :data:`KNOWN_LARGE`); a listed module
  that grows past its recorded size, or a new offence, fails.

On success it prints ``structure check: OK (N files)`` and exits 0.
"""

from __future__ import annotations

import argparse
import ast
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DEFAULT_MAX_LINES = 120
DEFAULT_MAX_PARAMS = 15
#: Names with a leading underscore that their library documents as public API.
PUBLIC_BY_DESIGN = {"os._exit", "sys._getframe"}


def is_private(name: str) -> bool:
    """One leading underscore and not a dunder (``_x`` yes; ``__x__``, ``x`` no)."""
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


@dataclass(frozen=True)
class ModuleInfo:
    """Where a scanned file sits: its dotted name, its package and its import root."""

    name: str  # dotted module name, e.g. "heapflow.analysis.base"
    package: str  # dotted package (directory) the module lives in; "" for a loose file
    root: Path  # directory that holds the top-level package


def module_info(path: Path) -> ModuleInfo:
    """Dotted name of ``path``, found by walking up while ``__init__.py`` exists."""
    path = path.resolve()
    parts: list[str] = []
    directory = path.parent
    while (directory / "__init__.py").is_file():
        parts.insert(0, directory.name)
        directory = directory.parent
    package = ".".join(parts)
    if path.name == "__init__.py":
        name = package
    else:
        name = ".".join([*parts, path.stem])
    return ModuleInfo(name=name, package=package, root=directory)


def resolve_from(info: ModuleInfo, module: str | None, level: int) -> str | None:
    """Absolute module named by ``from <level dots><module> import ...`` in ``info``."""
    if level == 0:
        return module
    parts = info.package.split(".") if info.package else []
    if level - 1 > len(parts) or (level - 1 == len(parts) and not module):
        return None  # beyond the top-level package: Python would refuse it too
    base = parts[: len(parts) - (level - 1)]
    if module:
        base.append(module)
    return ".".join(base) or None


def _kind_on_disk(dotted: str, root: Path) -> str | None:
    """"package", "module" or None (not found under ``root``)."""
    target = root.joinpath(*dotted.split("."))
    if (target / "__init__.py").is_file():
        return "package"
    if target.with_suffix(".py").is_file():
        return "module"
    return None


def owner_package(dotted: str, info: ModuleInfo) -> str:
    """Package (directory) that holds the object named ``dotted``.

    The longest prefix of ``dotted`` found on disk decides: a package holds its
    own names, a module file belongs to its parent package.  A name that is not
    found (a third-party module, say) is taken as a package of its own, unless
    it is the scanning module's own package.
    """
    parts = dotted.split(".")
    for n in range(len(parts), 0, -1):
        prefix = ".".join(parts[:n])
        kind = _kind_on_disk(prefix, info.root)
        if kind == "package":
            return prefix
        if kind == "module":
            return ".".join(parts[: n - 1])
    return dotted


@dataclass
class Offence:
    path: str
    line: int
    message: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.message}"


def is_cli_command(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """A typer/click command (decorated ``@app.command(...)``): its parameters are the
    command's options, so the parameter limit does not apply to it."""
    for dec in node.decorator_list:
        func = dec.func if isinstance(dec, ast.Call) else dec
        if isinstance(func, ast.Attribute) and func.attr == "command":
            return True
    return False


def count_params(args: ast.arguments) -> int:
    positional = [*args.posonlyargs, *args.args]
    n = len(positional) + len(args.kwonlyargs)
    n += (args.vararg is not None) + (args.kwarg is not None)
    if positional and positional[0].arg in ("self", "cls"):
        n -= 1
    return n


class _Checker(ast.NodeVisitor):
    def __init__(self, shown: str, info: ModuleInfo, max_lines: int, max_params: int):
        self.shown = shown
        self.info = info
        self.max_lines = max_lines
        self.max_params = max_params
        self.offences: list[Offence] = []
        self.scope: list[str] = []
        # name bound by an import -> the absolute dotted name it stands for
        self.imported: dict[str, str] = {}

    def add(self, node: ast.AST, message: str) -> None:
        self.offences.append(Offence(self.shown, node.lineno, message))

    def foreign(self, dotted: str) -> bool:
        return owner_package(dotted, self.info) != self.info.package

    # functions -----------------------------------------------------------
    def _function(self, node: ast.FunctionDef | ast.AsyncFunctionDef) -> None:
        qualname = ".".join([*self.scope, node.name])
        length = node.end_lineno - node.lineno + 1
        if length > self.max_lines:
            self.add(
                node, f"function {qualname} is {length} lines long (max {self.max_lines})"
            )
        n = count_params(node.args)
        if n > self.max_params and not is_cli_command(node):
            self.add(node, f"function {qualname} has {n} parameters (max {self.max_params})")
        self.scope.append(node.name)
        self.generic_visit(node)
        self.scope.pop()

    visit_FunctionDef = _function
    visit_AsyncFunctionDef = _function

    def visit_ClassDef(self, node: ast.ClassDef) -> None:
        self.scope.append(node.name)
        self.generic_visit(node)
        self.scope.pop()

    # imports -------------------------------------------------------------
    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            parts = alias.name.split(".")
            for i, part in enumerate(parts):
                if i and is_private(part) and self.foreign(".".join(parts[:i])):
                    self.add(
                        node,
                        f"private module {alias.name} imported from another package "
                        f"({'.'.join(parts[:i])})",
                    )
                    break
            if alias.asname:
                self.imported[alias.asname] = alias.name
            else:
                self.imported[parts[0]] = parts[0]

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        module = resolve_from(self.info, node.module, node.level)
        if module is None:
            return
        for alias in node.names:
            if alias.name == "*":
                continue
            if is_private(alias.name) and self.foreign(module):
                self.add(
                    node, f"private name {alias.name} imported from another package ({module})"
                )
            self.imported[alias.asname or alias.name] = f"{module}.{alias.name}"

    def check_attributes(self, tree: ast.AST) -> None:
        """Private attributes read through names bound by imports (best effort)."""
        for node in ast.walk(tree):
            if not isinstance(node, ast.Attribute) or not is_private(node.attr):
                continue
            chain: list[str] = [node.attr]
            base = node.value
            while isinstance(base, ast.Attribute):
                chain.insert(0, base.attr)
                base = base.value
            if not isinstance(base, ast.Name) or base.id not in self.imported:
                continue
            owner = ".".join([self.imported[base.id], *chain[:-1]])
            if any(is_private(part) for part in chain[:-1]):
                continue  # reported at the innermost private attribute already
            if self.foreign(owner) and f"{owner}.{chain[-1]}" not in PUBLIC_BY_DESIGN:
                shown = ".".join([base.id, *chain])
                self.add(node, f"private attribute {shown} of another package ({owner})")


def check_file(path: Path, shown: str, max_lines: int, max_params: int) -> list[Offence]:
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    except SyntaxError as exc:
        return [Offence(shown, exc.lineno or 1, f"syntax error: {exc.msg}")]
    checker = _Checker(shown, module_info(path), max_lines, max_params)
    checker.visit(tree)
    checker.check_attributes(tree)
    checker.offences.sort(key=lambda o: o.line)
    return checker.offences


def python_files(paths: list[Path]) -> list[Path]:
    files: set[Path] = set()
    for p in paths:
        if p.is_file() and p.suffix == ".py":
            files.add(p)
        elif p.is_dir():
            files.update(f for f in p.rglob("*.py") if "__pycache__" not in f.parts)
    return sorted(files)


def _shown(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


# --- layers, circles and sizes (the heapflow package) -------------------------------

#: docs/architecture.md's layer table, bottom to top: (layer, module prefixes under
#: ``heapflow``). A module may import from its own layer and the ones below it; the
#: longest matching prefix decides a module's layer.
LAYERS = [
    ("shared", ["__init__", "feed", "config", "units", "io", "errors", "fixedmath",
                "provenance", "progress"]),
    ("model", ["model"]),
    ("engine", ["dem"]),
    ("engines", ["engines", "backends"]),
    ("scene", ["heap"]),
    ("analysis, video", ["analysis", "video"]),
    ("report", ["report"]),
    ("workflows", ["workflows", "video.pipeline", "study", "bench"]),
    ("CLI", ["cli", "commands"]),
]
MAX_MODULE_LINES = 800
MAX_CLASS_LINES = 400
#: Upward imports the code had when the rule came in: (importer prefix, imported prefix)
#: -> reason. Issue 24, item 2: the LAMMPS runner calls back into the scene's runner.
KNOWN_UPWARD = {
    ("heapflow.backends.lammps", "heapflow.heap"): "issue 24 item 2 (one runner)",
    ("heapflow.backends.lammps_worker", "heapflow.heap"): "issue 24 item 2 (one runner)",
    ("heapflow.backends.lammps_deck", "heapflow.heap"): "split out of backends.lammps "
    "(issue 24 item 2, the deck writer in its own module): the same import of the scene's "
    "config resolution",
}
#: Function-level imports that close a circle, when the rule came in: (importer,
#: imported) -> reason.
KNOWN_CIRCLES = {
    ("heapflow.analysis.base", "heapflow.analysis.dumpset"): "issue 24 item 3 (one frame "
    "pipeline: FrameSource picks the dump reader)",
    ("heapflow.analysis.dumpset", "heapflow.analysis.fields"): "issue 24 item 3",
    ("heapflow.study.analysis", "heapflow.study.report"): "issue 27's new package",
}
#: Modules and classes over the caps when the rule came in, with their size then (lines):
#: they may shrink, not grow.
KNOWN_LARGE = {
    "heapflow.backends.lammps": 891, "heapflow.dem.kernels": 865,
    "heapflow.dem.cuda_simulation.CudaSimulation": 550,
    "heapflow.dem.simulation.Simulation": 740, "heapflow.heap.scene.HeapScene": 610,
}


def layer_of(dotted: str) -> int | None:
    """Index in :data:`LAYERS` of a ``heapflow`` module (None: not in the package)."""
    parts = dotted.split(".")
    if not parts or parts[0] != "heapflow":
        return None
    rel = parts[1:] or ["__init__"]
    best, best_len = None, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for pre in prefixes:
            pp = pre.split(".")
            if rel[: len(pp)] == pp and len(pp) > best_len:
                best, best_len = i, len(pp)
    return best


def _known(pairs, a: str, b: str) -> bool:
    return any((a == x or a.startswith(x + ".")) and (b == y or b.startswith(y + "."))
               for x, y in pairs)


def module_imports(path: Path, info: ModuleInfo) -> list[tuple[str, int, bool]]:
    """(imported module, line, inside a function) for the imports of ``path`` that name
    modules under the same import root (a name imported from a package that is itself a
    module file counts as that module)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out: list[tuple[str, int, bool]] = []

    def target(dotted: str) -> str | None:
        parts = dotted.split(".")
        for n in range(len(parts), 0, -1):
            pre = ".".join(parts[:n])
            if _kind_on_disk(pre, info.root):
                return pre
        return None

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.Import):
                for alias in child.names:
                    t = target(alias.name)
                    if t:
                        out.append((t, child.lineno, in_function))
            elif isinstance(child, ast.ImportFrom):
                module = resolve_from(info, child.module, child.level)
                if module:
                    for alias in child.names:
                        t = target(f"{module}.{alias.name}") or target(module)
                        if t:
                            out.append((t, child.lineno, in_function))
            visit(child, inner)

    visit(tree, False)
    return out


def check_layers(files: list[Path]) -> list[Offence]:
    """The package-wide rules: upward imports, hidden circles, module and class sizes."""
    offences: list[Offence] = []
    graph: dict[str, set[str]] = {}
    hidden: list[tuple[str, str, str, int]] = []
    for f in files:
        info = module_info(f)
        me = layer_of(info.name)
        if me is None:
            continue
        shown = _shown(f)
        try:
            imports = module_imports(f, info)
        except SyntaxError:
            continue  # reported by check_file
        for t, line, in_function in imports:
            if t == info.name:
                continue
            graph.setdefault(info.name, set()).add(t)
            other = layer_of(t)
            if other is not None and other > me and not _known(KNOWN_UPWARD, info.name, t):
                offences.append(Offence(shown, line, (
                    f"{info.name} (layer {LAYERS[me][0]}) imports {t} (layer "
                    f"{LAYERS[other][0]}, higher): docs/architecture.md, Layers")))
            if in_function:
                hidden.append((info.name, t, shown, line))
        text = f.read_text(encoding="utf-8")
        sizes = [(info.name, len(text.splitlines()), MAX_MODULE_LINES, 1, "module")]
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ClassDef):
                sizes.append((f"{info.name}.{node.name}", node.end_lineno - node.lineno + 1,
                              MAX_CLASS_LINES, node.lineno, "class"))
        for name, n, cap, line, kind in sizes:
            limit = KNOWN_LARGE.get(name, cap)
            if n > limit:
                why = (f"grew past its recorded {limit}" if name in KNOWN_LARGE
                       else f"max {cap}")
                offences.append(Offence(shown, line, f"{kind} {name} is {n} lines ({why})"))

    def reaches(src: str, dst: str) -> bool:
        seen, todo = {src}, [src]
        while todo:
            for nxt in graph.get(todo.pop(), ()):
                if nxt == dst:
                    return True
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return False

    for a, b, shown, line in hidden:
        if reaches(b, a) and not _known(KNOWN_CIRCLES, a, b):
            offences.append(Offence(shown, line, (
                f"the import of {b} inside a function hides a circle: {b} imports {a} "
                "(directly or not)")))
    unique: dict[str, Offence] = {}
    for o in offences:  # one per line and message (a line may import several names)
        unique.setdefault(str(o), o)
    return list(unique.values())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="*", type=Path, help="files or folders (default: src)")
    parser.add_argument("--max-lines", type=int, default=DEFAULT_MAX_LINES)
    parser.add_argument("--max-params", type=int, default=DEFAULT_MAX_PARAMS)
    args = parser.parse_args(argv)
    paths = args.paths or [REPO / "src"]
    missing = [p for p in paths if not p.exists()]
    if missing:
        for p in missing:
            print(f"structure check: no such path: {p}", file=sys.stderr)
        return 2
    files = python_files(paths)
    offences: list[Offence] = []
    for f in files:
        offences.extend(check_file(f, _shown(f), args.max_lines, args.max_params))
    offences.extend(check_layers(files))
    if offences:
        for o in offences:
            print(o)
        print(
            f"structure check: {len(offences)} offence(s) in {len(files)} files",
            file=sys.stderr,
        )
        return 1
    print(f"structure check: OK ({len(files)} files)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
