"""The package's build backend: maturin's, building a wheel for any x86-64 Linux.

`pip wheel ./python` and `pip install ./python` call it. maturin's PEP 517 backend builds for
the building machine's glibc unless told otherwise (`--compatibility off`); this asks for
manylinux2014 (glibc 2.17 and newer) linked by zig (the `ziglang` package from PyPI), so the
wheel installs and runs on other machines without a Rust toolchain. Arguments given with
`--config-settings build-args=...` or MATURIN_PEP517_ARGS replace these.
"""

import os

import maturin
from maturin import (  # noqa: F401  (the rest of the PEP 517 interface, as maturin has it)
    build_sdist,
    get_requires_for_build_sdist,
    get_requires_for_build_wheel,
    prepare_metadata_for_build_wheel,
)

PORTABLE = "--compatibility manylinux2014 --zig"


def _settings(config_settings):
    cs = dict(config_settings or {})
    if "build-args" not in cs and "maturin.build-args" not in cs and not os.getenv("MATURIN_PEP517_ARGS"):
        cs["build-args"] = PORTABLE
    return cs


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    return maturin.build_wheel(wheel_directory, _settings(config_settings), metadata_directory)


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    return maturin.build_editable(wheel_directory, config_settings, metadata_directory)
