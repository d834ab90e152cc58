"""Fixtures for the fmpy validation of flexplant FMUs.

FMUs are built with `cargo run --release -p fmu-build -- SCENE -o OUT.fmu`
(once per scene and session); scenes and data for tests are generated with
numpy into temporary directories.
"""
import os
import pathlib
import subprocess

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def build_fmu(scene, out):
    """Package `scene` into `out` with fmu-build; fail the test with its output."""
    cmd = ["cargo", "run", "--quiet", "--release", "-p", "fmu-build", "--", str(scene), "-o", str(out)]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if p.returncode != 0:
        pytest.fail(f"fmu-build failed for {scene}:\n{p.stdout}\n{p.stderr}")
    return pathlib.Path(out)


@pytest.fixture(scope="session")
def fmu_factory(tmp_path_factory):
    """build(scene) -> path of the .fmu (cached per scene for the session)."""
    cache = {}
    out_dir = tmp_path_factory.mktemp("fmus")

    def build(scene):
        scene = pathlib.Path(scene).resolve()
        if scene not in cache:
            name = "_".join(scene.relative_to(scene.anchor).parts[-3:]).replace(".toml", "")
            cache[scene] = build_fmu(scene, out_dir / f"{len(cache)}_{name}.fmu")
        return cache[scene]

    return build


@pytest.fixture(scope="session")
def ltv_case(tmp_path_factory, fmu_factory):
    """ltv_case(name, arrays, toml_extra="") -> FMU of an ltv scene with `arrays`."""

    def make(name, arrays, extra=""):
        d = tmp_path_factory.mktemp(name)
        np.savez(d / "data.npz", **arrays)
        (d / "scene.toml").write_text(
            f'[plant]\nkind = "ltv"\ndata = "data.npz"\nname = "{name}"\n{extra}\n'
        )
        return fmu_factory(d / "scene.toml")

    return make


@pytest.fixture(scope="session")
def oscillator_fmu(fmu_factory):
    return fmu_factory(ROOT / "examples" / "ltv_oscillator" / "scene.toml")


def example_scenes():
    return sorted((ROOT / "examples").glob("**/scene.toml"))
