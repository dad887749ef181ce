"""Try malformed inputs on the command line and report how each ended.

Run: python scripts/fuzz_inputs.py [--cases N] [--seed S]
Mutates the shipped scenarios and coefficient sets (a value replaced by a value of another type, a
negative, zero, NaN, a huge number, a key renamed, a table replaced by a string, bytes that are not
UTF-8, the file truncated) and runs `auv-sim run` on each with a short duration. Every case must end
with status 0, 1 or 2, never a traceback; the script prints the tally and any case that did not.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import random
import re
import tempfile
import traceback
from pathlib import Path

from auv_sim.cli import main
from auv_sim.experiments.scenario import SCENARIO_DIR
from auv_sim.vehicle.coefficients import DATA_DIR

VALUES = ['true', '"text"', "-1.0", "0", "nan", "inf", "1e12", "[1, 2]", "{ a = 1 }", '""', "-0.0", "3"]


def mutate(text: str, rng: random.Random) -> bytes:
    lines = text.splitlines()
    i = rng.randrange(len(lines))
    kind = rng.choice(["value", "value", "value", "key", "table", "truncate", "bytes"])
    if kind == "truncate":
        return "\n".join(lines)[: rng.randrange(len(text))].encode()
    if kind == "bytes":
        return text.encode()[:200] + b"\xff\xfe" + text.encode()[200:]
    m = re.match(r"(\s*)([A-Za-z_][\w.]*)\s*=\s*(.*)", lines[i])
    if not m:
        return text.encode()
    indent, key, _ = m.groups()
    if kind == "key":
        lines[i] = f"{indent}{key}x = {m.group(3)}"
    elif kind == "table":
        lines[i] = f'{indent}{key} = "{key}"'
    else:
        if "value =" in lines[i]:  # a coefficient entry: change its value only
            lines[i] = re.sub(r"value = [^,]*", f"value = {rng.choice(VALUES)}", lines[i])
        else:
            lines[i] = f"{indent}{key} = {rng.choice(VALUES)}"
    return ("\n".join(lines) + "\n").encode()


def main_(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    scenarios = sorted(SCENARIO_DIR.glob("*.toml"))
    sets = sorted(DATA_DIR.glob("*.toml"))
    tally: dict[int, int] = {}
    bad = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for n in range(args.cases):
            if rng.random() < 0.5:
                src = rng.choice(scenarios)
                target = tmp / f"case{n}.toml"
                target.write_bytes(mutate(src.read_text(), rng))
                argv = ["run", str(target), "--duration", "2", "--no-record", "--out", str(tmp / "out")]
            else:
                src = rng.choice(sets)
                target = tmp / f"set{n}.toml"
                target.write_bytes(mutate(src.read_text(), rng))
                argv = (["openloop", "--set", str(target), "--duration", "1", "--out", str(tmp / "o.csv")]
                        if "kind = \"nonlinear\"" in src.read_text() else ["design", "--set", str(target)])
            err = io.StringIO()
            try:
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                    rc = main(argv)
            except BaseException:  # noqa: BLE001 - a crash is what we look for
                rc = -1
                err.write(traceback.format_exc())
            tally[rc] = tally.get(rc, 0) + 1
            lines = err.getvalue().strip().splitlines()
            if rc not in (0, 1, 2) or (rc == 2 and len([x for x in lines if "error" in x]) != 1):
                bad.append((src.name, target.read_bytes()[:0], argv, err.getvalue()[-600:]))
    print(f"{args.cases} cases: " + ", ".join(f"exit {k}: {v}" for k, v in sorted(tally.items())))
    for name, _, argv, text in bad:
        print(f"--- from {name}: {' '.join(argv)}\n{text}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main_())
