"""Build hook: the wheel carries the web pages' vendor modules (three.js, urdf-loader), copied
from ``src/ardemo/server/web/node_modules`` by ``src/ardemo/server/webbuild.py`` (see there), so
``pip install`` of the wheel serves the pages without npm. Everything else is in pyproject.toml."""

import runpy
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
WEB = HERE / "src" / "ardemo" / "server" / "web"


class build_py_with_vendor(build_py):
    def run(self):
        super().run()
        out = Path(self.build_lib) / "ardemo" / "server" / "web" / "vendor"
        if (WEB / "node_modules").is_dir():
            runpy.run_path(str(WEB.parent / "webbuild.py"))["build"](WEB, out)
        elif (WEB / "vendor").is_dir():  # a source tree with prebuilt modules (an sdist)
            self.copy_tree(str(WEB / "vendor"), str(out))
        else:
            print("warning: no web vendor modules (run `npm ci` in src/ardemo/server/web); the wheel's pages will answer 503", file=sys.stderr)


setup(cmdclass={"build_py": build_py_with_vendor})
