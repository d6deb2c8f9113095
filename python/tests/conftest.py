"""Shared fixtures: the armsight command line (to compare against) and the repository's paths."""

import os
import pathlib
import shutil

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


def armsight_binary() -> pathlib.Path:
    """The `armsight` command of this checkout's release build: $ARMSIGHT_BIN, else the cargo
    target folder's (CARGO_TARGET_DIR or target/), else one on PATH."""
    if os.environ.get("ARMSIGHT_BIN"):
        given = pathlib.Path(os.environ["ARMSIGHT_BIN"])
        if not given.is_file():
            pytest.fail(f"ARMSIGHT_BIN={given}: no such file")
        return given
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    built = target / "release" / "armsight"
    if built.is_file():
        return built
    found = shutil.which("armsight")
    if found is None:
        pytest.fail(
            "no armsight command to compare against: run `cargo build --release` first "
            "(or set ARMSIGHT_BIN)"
        )
    return pathlib.Path(found)


@pytest.fixture(scope="session")
def cli() -> pathlib.Path:
    return armsight_binary()
