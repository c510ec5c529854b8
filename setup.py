"""Build step of the pcckit wheel: the C runtime and the committed generated C go in as package data.

In the source tree they live in runtime/src, runtime/include and generated/ (outside the Python
package); the wheel carries them as pcckit/native/c/{src,include} and pcckit/generated, where
pcckit.native.cbuild.c_runtime_dir and pcckit.codegen.generate.default_output_dir find them.
Everything else is in pyproject.toml.
"""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
DATA = {  # source folder -> folder in the wheel, with the file patterns taken
    "runtime/src": ("pcckit/native/c/src", ("*.c", "*.h")),
    "runtime/include": ("pcckit/native/c/include", ("*.h",)),
    "generated": ("pcckit/generated", ("**/*.c", "**/*.h", "**/pcckit-manifest.json")),
}


class build_py_with_c(build_py):
    def run(self):
        super().run()
        if self.editable_mode:  # an editable install reads the source tree itself
            return
        for src, (dst, patterns) in DATA.items():
            for pattern in patterns:
                for f in sorted((ROOT / src).glob(pattern)):
                    if f.is_file():
                        target = Path(self.build_lib) / dst / f.relative_to(ROOT / src)
                        self.mkpath(str(target.parent))
                        self.copy_file(str(f), str(target))


setup(cmdclass={"build_py": build_py_with_c})
