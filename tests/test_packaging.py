"""The package as users install it: a wheel in a fresh virtual environment, run outside the checkout (issue #15)."""

import glob
import os
import subprocess
import sys
import sysconfig
import zipfile

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(command: list[str], **kwargs) -> subprocess.CompletedProcess:
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, **kwargs)
    assert done.returncode == 0, f"{' '.join(command)}:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done


@pytest.mark.slow
def test_wheel_ships_hyperparameters_and_trains(pendulum_dataset, tmp_path):
    # Build the wheel with the build tools at hand (no download)
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", REPO, "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels)])
    (wheel,) = glob.glob(str(wheels / "sb3_moorl-*.whl"))
    with zipfile.ZipFile(wheel) as archive:
        assert "sb3_moorl/zoo_hyperparams/moorl.yml" in archive.namelist()

    # A fresh venv that sees this environment's dependencies (torch, SB3, RL Zoo, ...) but not the editable install
    # of the checkout: a .pth line adds the site-packages folder, whose own .pth files (the editable finder) it skips
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)])
    python = str(venv / "bin" / "python")
    fresh_site = _run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip()
    with open(os.path.join(fresh_site, "dependencies.pth"), "w") as file:
        file.write(sysconfig.get_paths()["purelib"] + "\n")
    _run([python, "-m", "pip", "install", "--no-deps", "-q", wheel])

    # Outside the checkout: the package is the wheel's, and so is the YAML it finds
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    located = _run(
        [python, "-c", "import sb3_moorl.zoo.hyperparams as h; print(h.__file__); print(h.default_config_path())"],
        cwd=outside,
        env=env,
    ).stdout.split()
    assert all(path.startswith(str(venv)) for path in located), located
    moorl_train = str(venv / "bin" / "moorl-train")
    assert "--dataset" in _run([moorl_train, "--help"], cwd=outside, env=env).stdout
    done = _run(
        [moorl_train, "--dataset", "test/pendulum/random-v0", "-n", "50", "--eval-freq", "-1", "-f", "logs", "--seed", "0"],
        cwd=outside,
        env=env,
    )
    assert "entry 'Pendulum-v1' of " + os.path.join(str(venv), "lib") in done.stdout
    assert glob.glob(str(outside / "logs" / "moorl" / "Pendulum-v1__test-pendulum-random-v0_1" / "*.zip"))
