"""The packages of bbhgg form layers: a module imports only packages of a lower layer (no import runs back up).

Every ``import`` and ``from ... import`` of every module counts, including the ones inside functions (a lazy
import is still a dependency; it only hides a cycle). A new package must be placed in :data:`LAYERS`.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

import bbhgg

ROOT = Path(bbhgg.__file__).parent

#: Lowest first. A package may import the packages of the layers below its own, never its own layer's siblings
#: nor anything above.
LAYERS: list[tuple[str, ...]] = [
    ("geometry", "serialization", "_precision"),  # box geometry; pickle-free files of tensors; the CPU's fast dtype
    ("graph", "modules", "replay"),         # distance graphs, networks, replay buffers: no env
    ("envs", "hgg", "objectives"),          # the simulator; HGG on distances and buffers; the DDPG loss on networks
    ("perception",),                        # the object dataset renders the envs' scene
    ("transforms",),                        # TorchRL transforms over envs, perception and HGG
    ("pipeline",),                          # index inference: envs through transforms to graph regions
    ("train",),                             # the recipes' plumbing
]
RANK = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}


def _package_of(path: Path) -> str:
    rel = path.relative_to(ROOT)
    return rel.parts[0].removesuffix(".py")


def _imported_packages(source: str, module: str) -> set[str]:
    """The bbhgg subpackages (first component under ``bbhgg``) that ``source``, the module ``module``, imports."""
    found = set()
    parts = module.split(".")
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:                                   # relative: resolve against the importing module
                base = parts[: len(parts) - node.level]
                head = ".".join(base + ([node.module] if node.module else []))
            else:
                head = node.module or ""
            names = [head] + [f"{head}.{a.name}" for a in node.names]   # `from bbhgg import envs` names envs
        else:
            continue
        for name in names:
            bits = name.split(".")
            if bits[0] == "bbhgg" and len(bits) > 1 and bits[1] in _PACKAGES:
                found.add(bits[1])
    return found


_PACKAGES = {p.name.removesuffix(".py") for p in ROOT.iterdir()
             if (p.is_dir() and (p / "__init__.py").exists()) or (p.suffix == ".py" and p.name != "__init__.py")}


def _modules():
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = ["bbhgg", *rel.parts]
        if parts[-1] == "__init__":
            parts = parts[:-1] + ["__init__"]          # relative imports of a package resolve inside it
        yield path, ".".join(parts)


def _violations(path: Path, module: str, source: str) -> list[str]:
    own = _package_of(path)
    out = []
    for pkg in sorted(_imported_packages(source, module) - {own}):
        if own == "__init__":
            out.append(f"bbhgg/__init__.py imports bbhgg.{pkg} (the root must stay import-free)")
        elif RANK[pkg] >= RANK[own]:
            where = "above" if RANK[pkg] > RANK[own] else "beside"
            out.append(f"{path.relative_to(ROOT.parent)} ({own}, layer {RANK[own]}) imports bbhgg.{pkg} "
                       f"(layer {RANK[pkg]}, {where} it)")
    return out


def test_every_package_has_a_layer():
    assert _PACKAGES - {"__init__"} == set(RANK), (
        f"place the new package(s) {sorted(_PACKAGES - set(RANK))} in LAYERS; "
        f"drop the gone one(s) {sorted(set(RANK) - _PACKAGES)}")


def test_no_import_runs_back_up():
    bad = []
    for path, module in _modules():
        bad += _violations(path, module, path.read_text())
    assert not bad, "imports that run back up the layers:\n" + "\n".join(bad)


def test_the_scan_sees_the_imports():
    """Guard against a scan that finds nothing: known edges, lazy and relative imports are seen."""
    edges = {}
    for path, module in _modules():
        edges.setdefault(_package_of(path), set()).update(_imported_packages(path.read_text(), module))
    assert {"envs", "hgg", "perception"} <= edges["transforms"]
    assert "pipeline" in edges["train"]          # bbhgg.train.builder imports it inside a function
    assert _imported_packages("def f():\n    from ..transforms import goal\n", "bbhgg.perception.x") == {"transforms"}
    assert _imported_packages("from bbhgg import envs, __version__\n", "bbhgg.graph.x") == {"envs"}
    assert _imported_packages("import bbhgg.hgg.sampler as s\n", "bbhgg.envs.x") == {"hgg"}
    assert _imported_packages("from . import _arrays\n", "bbhgg.graph.__init__") == {"graph"}


@pytest.mark.parametrize("package, source, ok", [
    ("perception", "def f():\n    from bbhgg.transforms.perception import SlotsToBoxes\n", False),   # back up
    ("envs", "from bbhgg.hgg import HGGSampler\n", False),                                            # sibling
    ("transforms", "from bbhgg.perception import BboxEncoder\nimport torchrl\n", True),
    ("graph", "from bbhgg.geometry import box_iou\n", True),
])
def test_a_back_edge_fails(package, source, ok):
    path = ROOT / package / "x.py"
    assert (not _violations(path, f"bbhgg.{package}.x", source)) == ok
