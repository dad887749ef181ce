"""A regular (non-editable) install carries everything: built as a wheel and installed alone, the
package runs the README's main command from an empty folder (model, mesh, coefficient sets,
scenarios and weights all come from the installed files)."""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_runs_the_main_command_from_an_empty_folder(tmp_path):
    wheels, target, empty = tmp_path / "wheels", tmp_path / "site", tmp_path / "empty"
    empty.mkdir()
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(ROOT)],
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr
    (wheel,) = wheels.glob("auv_sim-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for needed in ("auv_sim/models/remus100.xml", "auv_sim/models/assets/remus100_hull.obj",
                   "auv_sim/vehicle/coefficients/prestero-appb.toml", "auv_sim/experiments/scenarios/mrac-step.toml",
                   "auv_sim/controllers/weights/nn_mrac-prestero-appb.npz", "auv_sim/vehicle/remus_native.c"):
        assert needed in names, needed
    assert any(n.endswith("licenses/LICENSE") for n in names)
    inst = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
                          capture_output=True, text=True, timeout=300)
    assert inst.returncode == 0, inst.stderr
    env = {**os.environ, "PYTHONPATH": str(target), "MUJOCO_GL": "disable"}
    env["AUV_SIM_CACHE"] = str(tmp_path / "cache")  # the native library is built from the installed source
    where = subprocess.run([sys.executable, "-c", "import auv_sim.vehicle.plant as p; print(p.MODEL_PATH); "
                            "print(p.RemusPlant().backend)"], cwd=empty, env=env, capture_output=True, text=True)
    model_path, backend = where.stdout.split()
    assert model_path.startswith(str(target)) and backend == "native", where.stdout + where.stderr
    run = subprocess.run([sys.executable, "-m", "auv_sim.cli", "run", "--duration", "12"], cwd=empty, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "| mrac-step |" in run.stdout
    assert json.loads((empty / "runs" / "mrac-step.json").read_text())["status"] == "ok"
    assert (empty / "runs" / "mrac-step.rrd").stat().st_size > 10_000
    version = subprocess.run([sys.executable, "-m", "auv_sim.cli", "--version"], cwd=empty, env=env,
                             capture_output=True, text=True)
    assert version.stdout.startswith("auv-sim 0.")
