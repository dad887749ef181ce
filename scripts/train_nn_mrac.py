"""Train the NN-MRAC network(s) by Levenberg-Marquardt and write nn_mrac-<set>.npz files.

Run: python scripts/train_nn_mrac.py [--variant robust|paper] [--design SET ...] [--iterations N] [--seed S] [--out DIR]
One weights file per design model; the defaults train both the linear-plant design (Prestero
Table 9.3) and the nonlinear-plant design (linearised prestero-appb). --variant robust (default)
trains on the rich commands with the rest penalty (TrainingConfig's defaults, about 5-12 min per
design on a loaded 2-core machine), --variant paper on +2 m steps alone (PAPER_TRAINING): the
settings each file records in its meta["training"] reproduce it. Files go to runs/weights/
unless --out says otherwise: the shipped weights (controllers/weights/) are replaced only by
--out controllers/weights. A scenario uses other weights with controller.settings.weights = PATH.
"""

import argparse
import sys
from pathlib import Path

from auv_sim.common.atomic import output_folder
from auv_sim.controllers.nn_mrac import weights_path
from auv_sim.vehicle.linear import from_coefficients

try:
    from auv_sim.controllers.nn_training import PAPER_TRAINING, TrainingConfig, train
except ImportError as e:  # torch missing: one line saying what to install, and exit 2 (bad set-up, like bad input)
    print(f"train_nn_mrac.py: {e}", file=sys.stderr)
    raise SystemExit(2) from None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design", nargs="+", default=["prestero-table-9.3", "prestero-appb"])
    ap.add_argument("--variant", default="robust", choices=["robust", "paper"])
    ap.add_argument("--iterations", type=int, default=None, help="LM iterations (default: the variant's)")
    ap.add_argument("--hidden", type=int, default=TrainingConfig.hidden)
    ap.add_argument("--inputs", default=TrainingConfig.inputs, choices=["paper", "paper+state"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("runs/weights"),
                    help="folder for the weights (default runs/weights; controllers/weights replaces the shipped ones)")
    args = ap.parse_args()
    out = output_folder(args.out, "--out")
    for design in args.design:
        target = out / weights_path(from_coefficients(design), args.variant).name
        base = PAPER_TRAINING if args.variant == "paper" else {}
        if args.iterations is not None:
            base = {**base, "iterations": args.iterations}
        path, meta = train(TrainingConfig(design=design, hidden=args.hidden, inputs=args.inputs, seed=args.seed,
                                          **base), out=target)
        print(f"{path}: {meta['iterations']} LM iterations in {meta['train_seconds']:.1f} s, loss "
              f"{meta['loss_initial']:.4g} -> {meta['loss_final']:.4g}, RMS tracking error over "
              f"{len(meta['runs'])} runs {meta['rms_tracking_error_untrained_m'] * 100:.2f} cm untrained -> "
              f"{meta['rms_tracking_error_m'] * 100:.2f} cm")


if __name__ == "__main__":
    main()
