"""The native plant: remus_native.c compiled against the MuJoCo headers in the installed wheel,
loaded with ctypes, and the parameter layout it reads from the model.

The library is built on first use (about 0.3 s with gcc -O2) into a cache folder keyed by the
source, the MuJoCo version and the compiler flags: ``$AUV_SIM_CACHE``, else
``$XDG_CACHE_HOME/auv-sim``, else ``~/.cache/auv-sim``. A record beside it (size, SHA-256, MuJoCo
version) is checked before every load, so a truncated or replaced file is rebuilt, not loaded. Loading checks that the headers it was
compiled against are the running MuJoCo's (``mjVERSION_HEADER`` against ``mj_version()``).
Without a C compiler the plant falls back to the NumPy backend and says why.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np

from ..common.atomic import sync_file, sync_folder
from ..common.cache import cache_dir

SOURCE = Path(__file__).with_name("remus_native.c")
NUMERIC = "auv_sim_remus"
MAGIC, LAYOUT = 20261213.0, 1.0
# header slots (remus_native.c, enum H_*)
(H_MAGIC, H_LAYOUT, H_BACKEND, H_CORIOLIS, H_ADDED_MASS, H_BODY, H_DOF, H_NPAIRS, H_BUOYANCY,
 H_COMBINED, H_PAIRS, H_MA, H_GAIN, H_RCB, H_SIZE) = range(15)
# ---- the stern plane's lift model (fin_model.FinAerodynamics) ----
H_FIN_MODEL, H_FIN_X, H_FIN_STALL, H_FIN_POST, H_FIN_INDUCED = range(15, 20)
H_COUNT = 20
# mjData.userdata slots (enum U_*)
(U_FIN, U_FIN_CMD, U_RUDDER, U_CURRENT, U_DIST, U_FIN_LIMIT, U_FIN_TAU, U_FIN_RATE, U_SINE_AMP, U_SINE_FREQ,
 U_SINE_WHERE, U_SINE_MOMENT) = (0, 1, 2, 3, 6, 12, 13, 14, 15, 16, 17, 18)
(U_HDG_ON, U_HDG_REF, U_HDG_KV, U_HDG_KR, U_HDG_KPSI, U_HDG_KI, U_HDG_INT, U_RUDDER_LIMIT, U_FIN_DELAY_N,
 U_FIN_DELAY_AT) = range(19, 29)
# ---- servo and faults (faults.py; FinConfig deadband and resolution) ----
U_THRUST_FACTOR, U_FIN_FACTOR, U_FIN_DEADBAND, U_FIN_RESOLUTION, U_FAULT_N, U_FAULT_ACTIVE, U_FAULT_TAB = range(29, 36)
# then the fault table, faults.MAX_FAULTS * faults.WIDTH slots
# -- the propeller (propeller.py; remus_native.c's block of the same name; its efficiency is U_THRUST_FACTOR) --
(U_PROP_ON, U_RPM, U_RPM_CMD, U_RPM_GAIN, U_PROP_AT, U_PROP_BT, U_PROP_AQ, U_PROP_BQ,
 U_RPM_SCHED_N, U_RPM_SCHED_AT) = range(U_FAULT_TAB + 8 * 5, U_FAULT_TAB + 8 * 5 + 10)
# -- end of the propeller block --
U_COUNT = U_RPM_SCHED_AT + 1  # then the fin command's delay line (U_FIN_DELAY_N slots), then the rpm schedule (2 U_RPM_SCHED_N)
SINE_WHERE = {"none": 0.0, "fin": 1.0, "pitch-moment": 2.0}
BACKEND_NATIVE, BACKEND_PYTHON = 1.0, 0.0
CFLAGS = ["-O2", "-fPIC", "-shared", "-std=c11", "-fno-fast-math"]
PASSIVE = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)


class NativeUnavailable(RuntimeError):
    """The native library cannot be built or loaded here; the message says why."""


def _mujoco_dir() -> Path:
    return Path(mujoco.__file__).parent


def _compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise NativeUnavailable("no C compiler found (set CC, or install gcc); the native plant needs one "
                                "once to build auv_sim/vehicle/remus_native.c")
    return cc


def build(force: bool = False) -> Path:
    """The library's path in the cache, compiled once per source, MuJoCo version and flags. A cached
    file whose size, SHA-256 or MuJoCo version differs from its record (``.json`` beside it) is
    rebuilt; the build is atomic (compiled under a temporary name, synced, renamed), so an
    interrupted build or a damaged file never stays in place."""
    mj = _mujoco_dir()
    libs = sorted(mj.glob("libmujoco.so*")) or sorted(mj.glob("libmujoco*.dylib"))
    if not libs or not (mj / "include" / "mujoco" / "mujoco.h").exists():
        raise NativeUnavailable(f"the mujoco package at {mj} has no headers or library to build against")
    key = hashlib.sha256(SOURCE.read_bytes() + mujoco.__version__.encode() + " ".join(CFLAGS).encode()
                         + sys.platform.encode()).hexdigest()[:16]
    out = cache_dir() / f"remus_native-{mujoco.__version__}-{key}.so"
    if not force and cache_problem(out) is None:
        return out
    return compile_cached(SOURCE, out, [*CFLAGS, f"-I{mj / 'include'}"],
                          [str(libs[0]), f"-Wl,-rpath,{mj}", "-lm"])


def compile_cached(source: Path, out: Path, flags: list[str], link: list[str]) -> Path:
    """Compile ``source`` into the cached library ``out`` (``cc flags source -o out link``) under a
    temporary name, then commit it with its record (:func:`_commit`); NativeUnavailable naming the
    problem where there is no compiler, the build fails or the cache cannot be written."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.part")
    cmd = [_compiler(), *flags, str(source), "-o", str(tmp), *link]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    except OSError as e:
        raise NativeUnavailable(f"cannot run the C compiler {cmd[0]}: {e}") from None
    except subprocess.TimeoutExpired:
        tmp.unlink(missing_ok=True)
        raise NativeUnavailable(f"compiling {source.name} took over 120 s; gave up") from None
    if res.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise NativeUnavailable(f"compiling {source.name} failed: {res.stderr.strip()[:400]}")
    try:
        _commit(tmp, out)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise NativeUnavailable(f"cannot write {out.name} into {out.parent}: {e.strerror or e}") from None
    return out


def _record_path(lib: Path) -> Path:
    return lib.with_name(lib.name + ".json")


def _record(lib: Path) -> dict:
    """What a sound copy of ``lib`` is: its size, its SHA-256 and the MuJoCo it was built against."""
    data = lib.read_bytes()
    return {"size": len(data), "sha256": hashlib.sha256(data).hexdigest(), "mujoco": mujoco.__version__,
            "mj_version": mujoco.mj_version()}


def cache_problem(lib: Path) -> str | None:
    """Why the cached ``lib`` must be rebuilt ("missing", "no record", "size differs", ...), or None if
    it matches the record written when it was built."""
    import json

    if not lib.is_file():
        return "missing"
    try:
        want = json.loads(_record_path(lib).read_text(encoding="utf-8"))
        have = _record(lib)
    except (OSError, ValueError):
        return "no readable record beside it"
    for field in ("size", "sha256", "mujoco", "mj_version"):
        if not isinstance(want, dict) or want.get(field) != have[field]:
            return f"{field} differs from its record"
    return None


def _commit(tmp: Path, out: Path) -> None:
    """Sync the freshly built ``tmp`` and its record, then rename both into place (the library first:
    a reader between the renames sees a mismatch and rebuilds, never a bad library it trusts)."""
    import json

    rec_tmp = tmp.with_name(tmp.name + ".json")
    try:
        rec_tmp.write_text(json.dumps(_record(tmp)), encoding="utf-8")
        for f in (tmp, rec_tmp):
            sync_file(f)
        os.replace(tmp, out)
        os.replace(rec_tmp, _record_path(out))
    except OSError:
        rec_tmp.unlink(missing_ok=True)  # the caller removes tmp; nothing half-written stays
        raise
    sync_folder(out.parent)


@functools.cache
def library() -> ctypes.CDLL:
    """The loaded native library (built if needed), ABI-checked against the running MuJoCo."""
    lib = ctypes.CDLL(str(build()))
    lib.auv_header_version.restype = ctypes.c_int
    if lib.auv_header_version() != mujoco.mj_version():
        raise NativeUnavailable(f"native library built for MuJoCo headers {lib.auv_header_version()}, "
                                f"running MuJoCo {mujoco.mj_version()}: delete {cache_dir()} to rebuild")
    lib.auv_userdata_size.restype = ctypes.c_int
    assert lib.auv_userdata_size() == U_COUNT
    lib.auv_step.restype = ctypes.c_int
    lib.auv_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_double,
                             ctypes.c_void_p, ctypes.c_void_p]
    lib.auv_batch_size.restype = ctypes.c_int
    for name in ("auv_batch_advance", "auv_batch_decode"):  # (batch, row, steps): no argtypes, the fastest call
        getattr(lib, name).restype = ctypes.c_int
    lib.auv_warning_size.restype = ctypes.c_int
    lib.auv_set_python_hook.argtypes = [ctypes.c_void_p]
    lib.auv_set_python_hook.restype = None
    lib.auv_last_warning.restype = ctypes.c_char_p
    lib.auv_clear_warning.restype = None
    return lib


def warning_callback():
    """The C function auv_warning as a ctypes function pointer for mujoco.set_mju_user_warning."""
    return ctypes.CFUNCTYPE(None, ctypes.c_char_p)(ctypes.cast(library().auv_warning, ctypes.c_void_p).value)


def last_warning() -> str:
    """MuJoCo's last warning on this thread while the plant's handler was installed ("" if none)."""
    return library().auv_last_warning().decode(errors="replace")


def passive_callback():
    """The C function auv_passive as a ctypes function pointer for mujoco.set_mjcb_passive."""
    return PASSIVE(ctypes.cast(library().auv_passive, ctypes.c_void_p).value)


def available() -> tuple[bool, str]:
    """(True, "") if the native library loads here, else (False, why)."""
    try:
        library()
    except (NativeUnavailable, OSError) as e:
        return False, str(e)
    return True, ""


def pack_parameters(hydro, *, backend: float, body: int, dof: int, buoyancy_n: float, r_cb,
                    ma_gain: np.ndarray) -> np.ndarray:
    """The model's parameter block: header, then the combined-force matrix, pair indices, M_A,
    the added-mass gain M_A (M_RB + M_A)^-1 and the CB position (remus_native.c reads it)."""
    comb = np.ascontiguousarray(hydro._combined, dtype=float)
    pairs = np.concatenate((hydro._pi, hydro._pj)).astype(float)
    blocks = [comb.ravel(), pairs, hydro.M_A.ravel(), np.asarray(ma_gain, float).ravel(), np.asarray(r_cb, float)]
    header = np.zeros(H_COUNT)
    offsets, at = [], H_COUNT
    for b in blocks:
        offsets.append(at)
        at += b.size
    header[[H_MAGIC, H_LAYOUT, H_BACKEND]] = MAGIC, LAYOUT, backend
    header[H_CORIOLIS] = float(hydro.effects.added_mass_coriolis)
    header[H_ADDED_MASS] = float(hydro.effects.added_mass)
    header[[H_BODY, H_DOF, H_NPAIRS, H_BUOYANCY]] = body, dof, len(hydro._pi), buoyancy_n
    header[[H_COMBINED, H_PAIRS, H_MA, H_GAIN, H_RCB]] = offsets
    header[H_SIZE] = at
    header[[H_FIN_MODEL, H_FIN_X, H_FIN_STALL, H_FIN_POST, H_FIN_INDUCED]] = hydro.fin_header()
    return np.concatenate([header, *blocks])


def parameter_size(hydro) -> int:
    n_pairs = len(hydro._pi)
    return H_COUNT + 6 * (9 + n_pairs) + 2 * n_pairs + 36 + 36 + 3
