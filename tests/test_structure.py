"""The tree stays readable as it grows (docs/architecture.md): small classes and modules, imports
at the top of a module unless one is expensive on a path that does not need it (then it says why),
and one public class per name, so a name found in a traceback or a doc means one thing."""

from __future__ import annotations

import ast
import io
import tokenize
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("camnet", "recordings", "labnode", "clusterhead", "calibration", "benchmarks")

MAX_METHODS = 20
MAX_ATTRIBUTES = 20  # instance attributes: dataclass fields and every self.x a method assigns
MAX_LINES = 600
MAX_FUNCTION_LEVEL_IMPORTS = 60



def source_files() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py") if "__pycache__" not in p.parts)


def rel(path: Path) -> str:
    return path.relative_to(REPO).as_posix()


def parsed(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), str(path))


def methods_and_attributes(cls: ast.ClassDef) -> tuple[int, set[str]]:
    """(methods defined in the class body, instance attribute names)."""
    methods = [n for n in cls.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    attrs = {n.target.id for n in cls.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)
             and "ClassVar" not in ast.unparse(n.annotation)}
    for method in methods:
        for node in ast.walk(method):
            targets = node.targets if isinstance(node, ast.Assign) else \
                [node.target] if isinstance(node, (ast.AnnAssign, ast.AugAssign)) else []
            attrs |= {e.attr for t in targets for e in ast.walk(t)
                      if isinstance(e, ast.Attribute) and isinstance(e.value, ast.Name) and e.value.id == "self"}
    return len(methods), attrs


def function_level_import_groups(tree: ast.Module) -> list[list[ast.stmt]]:
    """Runs of consecutive import statements inside a function (at any depth)."""
    groups: list[list[ast.stmt]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for name in ("body", "orelse", "finalbody", "handlers"):
            stmts = getattr(node, name, None)
            if not isinstance(stmts, list):
                continue
            run: list[ast.stmt] = []
            for stmt in stmts:
                if isinstance(stmt, (ast.Import, ast.ImportFrom)) and in_function:
                    run.append(stmt)
                    continue
                if run:
                    groups.append(run)
                    run = []
                visit(stmt, in_function or isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef)))
            if run:
                groups.append(run)

    visit(tree, False)
    return groups


def comments(text: str) -> dict[int, str]:
    """Line -> its comment, without the noqa/type-ignore markers (those are no reason)."""
    out = {}
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type == tokenize.COMMENT:
            words = tok.string.lstrip("#").split("#")[0].strip()
            if words and not words.startswith(("noqa", "type:")):
                out[tok.start[0]] = words
    return out


def test_no_class_has_more_than_20_methods_or_instance_attributes():
    too_big = []
    for path in source_files():
        for cls in (n for n in ast.walk(parsed(path)) if isinstance(n, ast.ClassDef)):
            n_methods, attrs = methods_and_attributes(cls)
            if n_methods > MAX_METHODS or len(attrs) > MAX_ATTRIBUTES:
                too_big.append(f"{rel(path)}:{cls.lineno} {cls.name}: {n_methods} methods, {len(attrs)} attributes")
    assert not too_big, "group what belongs together:\n" + "\n".join(too_big)


def test_the_class_counter_counts_what_a_reader_sees():
    tree = ast.parse("@dataclass\nclass A:\n    x: int\n    k: ClassVar[int] = 1\n"
                     "    def f(self):\n        self.y = self.z = 0\n        self.x += 1\n    def g(self): ...\n")
    n_methods, attrs = methods_and_attributes(tree.body[0])
    assert (n_methods, attrs) == (2, {"x", "y", "z"})


def test_no_module_is_over_600_lines():
    files = source_files() + sorted((REPO / "tests").rglob("*.py"))
    long = [f"{rel(p)}: {n} lines" for p in files if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES]
    assert not long, "\n".join(long)


def test_no_two_public_classes_share_a_name():
    where: dict[str, list[str]] = defaultdict(list)
    for path in source_files():
        for cls in (n for n in ast.walk(parsed(path)) if isinstance(n, ast.ClassDef)):
            if not cls.name.startswith("_"):
                where[cls.name].append(f"{rel(path)}:{cls.lineno}")
    shared = {name: places for name, places in where.items() if len(places) > 1}
    assert not shared, "\n".join(f"{name}: {', '.join(places)}" for name, places in sorted(shared.items()))


def test_imports_stand_at_the_top_unless_one_says_why_not():
    """At most 60 function-level imports outside tests; each run of them carries a comment with its
    reason (numba, rerun, cv2, gi, matplotlib or cryptography on a path that does not need it, ...)."""
    count, silent = 0, []
    for path in source_files():
        text = path.read_text(encoding="utf-8")
        said = comments(text)
        for group in function_level_import_groups(parsed(path)):
            count += len(group)
            if not any(line in said for line in range(group[0].lineno, group[-1].end_lineno + 1)):
                silent.append(f"{rel(path)}:{group[0].lineno}: {ast.unparse(group[0])}")
    assert count <= MAX_FUNCTION_LEVEL_IMPORTS, f"{count} function-level imports"
    assert not silent, "move these to the top of the module, or say in a comment why not:\n" + "\n".join(silent)


def test_the_import_counter_finds_runs_inside_functions_only():
    tree = ast.parse("import os\ndef f():\n    import a\n    import b\n    x = 1\n    if x:\n        import c\n"
                     "class K:\n    def g(self):\n        try:\n            import d\n        except ImportError:\n"
                     "            pass\n")
    runs = [[ast.unparse(s) for s in run] for run in function_level_import_groups(tree)]
    assert sorted(runs) == [["import a", "import b"], ["import c"], ["import d"]]
