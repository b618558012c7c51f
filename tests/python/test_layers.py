"""The package's import graph is its architecture: every import of one of its own modules sits
at the top of the importing module, and the imports between its modules have no cycle."""
import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[2] / "python" / "flexdlcc"


def _modules():
    """{dotted module name: (its file's syntax tree, its package)} for every .py of the package."""
    out = {}
    for f in sorted(ROOT.rglob("*.py")):
        parts = f.relative_to(ROOT.parent).with_suffix("").parts
        init = parts[-1] == "__init__"
        name = ".".join(parts[:-1] if init else parts)
        out[name] = (ast.parse(f.read_text()), name if init else ".".join(parts[:-1]))
    return out


def _own(node, package, modules=()):
    """The package's modules an import statement names ([] for another package's): `from X
    import a` names X.a when that is a module, else X."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "flexdlcc"]
    if node.level == 0:
        target = node.module or ""
    else:
        base = package.split(".")[:len(package.split(".")) - node.level + 1]
        target = ".".join(base + ([node.module] if node.module else []))
    if target.split(".")[0] != "flexdlcc":
        return []
    return [f"{target}.{a.name}" if f"{target}.{a.name}" in modules else target for a in node.names]


def _runs(module, importer):
    """What importing `module` runs from `importer`: it, and the __init__ of each package
    above it that is not one of the importer's own (those are being imported already)."""
    parts = module.split(".")
    return {".".join(parts[:k]) for k in range(1, len(parts) + 1)
            if not importer.startswith(".".join(parts[:k]) + ".")} - {"flexdlcc"}


def test_no_own_module_is_imported_inside_a_function():
    inside = []
    for name, (tree, package) in _modules().items():
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if isinstance(node, (ast.Import, ast.ImportFrom)) and _own(node, package):
                        inside.append(f"{name}.{fn.name}: {ast.unparse(node)}")
    assert not inside, inside


def test_the_imports_between_modules_have_no_cycle():
    mods = _modules()
    deps = {name: {r for node in tree.body if isinstance(node, (ast.Import, ast.ImportFrom))
                   for m in _own(node, package, mods) for r in _runs(m, name) if r in mods and r != name}
            for name, (tree, package) in mods.items()}
    state = {}

    def visit(m, path):
        assert state.get(m) != "open", " -> ".join(path + [m])
        if state.get(m) is None:
            state[m] = "open"
            for d in sorted(deps[m]):
                visit(d, path + [m])
            state[m] = "done"

    for m in sorted(deps):
        visit(m, [])
