"""The packages of crl form layers: no module imports a package of a higher layer.

Read from the source (ast), nothing is imported: `import crl.x`, `from crl.x import y`,
`from crl import x`, relative imports, and `importlib.import_module("crl.x")` with a literal
name, at any depth of a module (imports inside functions count too).
"""

import ast
import sys
from pathlib import Path

CRL = Path(__file__).resolve().parents[1] / "crl"

# Lowest first. A module may import its own package and any package of a lower layer; the
# packages of one layer are peers and import none of each other.
LAYERS = [
    ("util", "io", "proto", "caffe"),  # helpers, file formats (model files, .caffemodel), prototxt
    ("ops",),
    ("metrics",),      # tensor functions on disparity maps; the losses use their edge rule
    ("layers",),
    ("net",),
    ("data", "models"),
    ("baselines",),    # SGBM is inference's proxy for pixels the net cannot check itself
    ("train",),
    ("inference",),
    ("convert", "export"),
    ("ablation", "bench"),
    ("cli",),
]
# Modules that are not a package of their own: the compiled half of crl.ops.
OWNER = {"_C": "ops"}

# Upward imports allowed, each with why: (importing module, imported package). None now.
KNOWN_EXCEPTIONS = set()


def layer_of():
    return {package: level for level, packages in enumerate(LAYERS) for package in packages}


def module_name(path):
    parts = path.relative_to(CRL.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path):
    """Every crl module name `path` imports, absolute."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            found += [f"{module}.{alias.name}" for alias in node.names]
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)):
            found.append(node.args[0].value)
    return [module for module in found if module.split(".")[0] == "crl"]


def package_of(module):
    """`crl.train.segment` -> "train"; None for the package root itself."""
    parts = module.split(".")
    return OWNER.get(parts[1], parts[1]) if len(parts) > 1 else None


def upward_imports():
    """{(importing module, imported package): imported module} for every import that is not
    of its own package or a lower layer."""
    layers, found = layer_of(), {}
    for path in sorted(CRL.rglob("*.py")):
        name = module_name(path)
        own = package_of(name)
        if own is None:  # crl/__init__.py: the lazy entry points of the root
            continue
        for module in imported_modules(path):
            target = package_of(module)
            if target in (None, own) or target not in layers:
                continue
            if layers[target] >= layers[own]:
                found[(name, target)] = module
    return found


def test_every_package_has_a_layer():
    packages = {path.name for path in CRL.iterdir() if (path / "__init__.py").is_file()}
    assert packages == set(layer_of()), "place a new package in LAYERS (or drop a gone one)"


def test_no_package_imports_a_higher_one():
    found = upward_imports()
    unexpected = {key: module for key, module in found.items() if key not in KNOWN_EXCEPTIONS}
    lines = [f"{importer} imports {module} ({target} is not below {package_of(importer)})"
             for (importer, target), module in sorted(unexpected.items())]
    assert not lines, "\n".join(lines)


def test_the_known_exceptions_are_still_there():
    stale = KNOWN_EXCEPTIONS - set(upward_imports())
    assert not stale, f"fixed: remove {sorted(stale)} from KNOWN_EXCEPTIONS"


def test_the_reader_sees_each_kind_of_import(tmp_path, monkeypatch):
    root = tmp_path / "crl"
    (root / "low").mkdir(parents=True)
    source = root / "low" / "mod.py"
    source.write_text("import crl.a.x\nfrom crl.b import y\nfrom crl import c\nfrom . import d\n"
                      "from ..e.f import g\nimport os\n"
                      "def later():\n    importlib.import_module('crl.h')\n")
    monkeypatch.setattr(sys.modules[__name__], "CRL", root)
    assert imported_modules(source) == ["crl.a.x", "crl.b.y", "crl.c", "crl.low.d", "crl.e.f.g",
                                        "crl.h"]
