"""NN-MRAC (robust and paper variants) on the held-out 300 s missions on the nonlinear plant: steps
of +3, -4, +5, -3 m, ramps of 0.1 m/s both ways, the paper's sinusoid (auv_sim/experiments/missions.py).
The table in docs/controllers.md (NN-MRAC, "Missions"); tests/test_nn_mrac_robust.py runs shorter ones.

Run: python scripts/nn_mrac_missions.py [--scenarios nn-mrac-step nn-mrac-paper-step] [--duration 300]
                                        [--plant linear] [--governor pitch]
(``--plant linear``: the linear Table 9.3 plant, the study's, with its own design)
About 1 minute per scenario alone (noisy on a loaded machine).
"""

from __future__ import annotations

import argparse

from auv_sim.experiments.missions import MISSIONS, run_mission


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["nn-mrac-step", "nn-mrac-paper-step"])
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--plant", choices=["nonlinear", "linear"], default="nonlinear")
    ap.add_argument("--governor", choices=["none", "pitch"], default=None)
    a = ap.parse_args()
    from auv_sim.experiments.study import PLANTS

    plant = PLANTS["linear"] if a.plant == "linear" else None
    print("| scenario | mission | status | fin reversals (1/s) | saturated after 60 s | hold error (m) | "
          "fin peak to peak after 60 s (deg) | passes |")
    print("|---|---|---|---:|---:|---:|---:|---|")
    for sc in a.scenarios:
        for m in MISSIONS:
            r = run_mission(sc, m, a.duration, plant=plant, governor=a.governor)
            print(f"| {sc} | {m} | {r.status} | {r.fin_reversals_per_s:.2f} | {r.saturated_fraction:.3f} | "
                  f"{r.hold_error_m:.3f} | {r.fin_peak_to_peak_deg:.1f} | {'yes' if r.ok else 'no'} |", flush=True)


if __name__ == "__main__":
    main()
