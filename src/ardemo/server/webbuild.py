"""Build the pages' vendor modules into the package: the ES modules of three.js and urdf-loader
the headset and console pages import, copied from ``web/node_modules`` into ``web/vendor``.

A wheel built with ``node_modules`` present (``npm ci`` in ``server/web``, which
``scripts/install_browser.sh`` runs) carries the pages' whole module graph, so ``pip install`` of
the wheel is enough to serve the pages: no npm, no CDN. Only files reachable from the entry
modules through static ``import ... from '...'`` statements are copied (three's build plus the
few ``examples/jsm`` loaders, urdf-loader's ``src``), ~2 MB.

Standard library only: ``setup.py`` runs this file by path while building the wheel.
"""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

ENTRIES = {
    "three": ["build/three.module.js", "examples/jsm/controls/OrbitControls.js", "examples/jsm/loaders/STLLoader.js"],
    "urdf-loader": ["src/URDFLoader.js"],
}
"""Per npm package, the modules the pages (or the import map) name directly."""
EXTRA = {"three": ["LICENSE", "package.json"], "urdf-loader": ["LICENSE", "package.json"]}
_IMPORT = re.compile(r"""(?:import|export)\s[^'";]*?from\s*['"]([^'"]+)['"]|import\s*['"]([^'"]+)['"]""")
_BARE = {"three": "three/build/three.module.js"}
_BARE_PREFIX = {"three/examples/jsm/": "three/examples/jsm/", "three/addons/": "three/examples/jsm/"}


def _resolve(spec: str, here: Path, node_modules: Path) -> Path | None:
    """The file an import specifier names (relative, or a bare name of the import map)."""
    if spec.startswith("."):
        return (here.parent / spec).resolve()
    if spec in _BARE:
        return node_modules / _BARE[spec]
    for prefix, target in _BARE_PREFIX.items():
        if spec.startswith(prefix):
            return node_modules / (target + spec[len(prefix):])
    return None  # another package: not part of the graph we ship


def module_graph(node_modules: Path) -> list[Path]:
    """Every file reachable from :data:`ENTRIES` (paths inside ``node_modules``)."""
    todo = [node_modules / pkg / f for pkg, files in ENTRIES.items() for f in files]
    seen: set[Path] = set()
    while todo:
        p = todo.pop().resolve()
        if p in seen:
            continue
        if not p.is_file():
            raise FileNotFoundError(f"{p} (run `npm ci` in {node_modules.parent})")
        seen.add(p)
        for m in _IMPORT.finditer(p.read_text(encoding="utf-8", errors="replace")):
            target = _resolve(m.group(1) or m.group(2), p, node_modules.resolve())
            if target is not None and target.suffix == ".js":
                todo.append(target)
    return sorted(seen)


def build(web_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Copy the module graph from ``web_dir/node_modules`` to ``out_dir`` (default
    ``web_dir/vendor``), keeping each package's layout; returns the files written."""
    node_modules = (web_dir / "node_modules").resolve()
    out = (out_dir or web_dir / "vendor").resolve()
    files = module_graph(node_modules)
    for pkg, extra in EXTRA.items():
        files += [node_modules / pkg / f for f in extra if (node_modules / pkg / f).is_file()]
    if out.exists():
        shutil.rmtree(out)
    written = []
    for f in files:
        dest = out / f.resolve().relative_to(node_modules)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, dest)
        written.append(dest)
    return written


if __name__ == "__main__":  # python webbuild.py WEB_DIR [OUT_DIR]
    web = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent / "web"
    done = build(web, Path(sys.argv[2]) if len(sys.argv) > 2 else None)
    print(f"{len(done)} vendor files written")
