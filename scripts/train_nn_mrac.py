"""Train the NN-MRAC network(s) by Levenberg-Marquardt and write controllers/weights/nn_mrac-<set>.pt.

Run: python scripts/train_nn_mrac.py [--design SET ...] [--iterations N] [--seed S]
One weights file per design model; the defaults train both the linear-plant design (Prestero
Table 9.3) and the nonlinear-plant design (linearised prestero-appb).
"""

import argparse

from controllers.nn_training import TrainingConfig, train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design", nargs="+", default=["prestero-table-9.3", "prestero-appb"])
    ap.add_argument("--iterations", type=int, default=TrainingConfig.iterations)
    ap.add_argument("--hidden", type=int, default=TrainingConfig.hidden)
    ap.add_argument("--inputs", default=TrainingConfig.inputs, choices=["paper", "paper+state"])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for design in args.design:
        path, meta = train(TrainingConfig(design=design, iterations=args.iterations, hidden=args.hidden,
                                          inputs=args.inputs, seed=args.seed))
        print(f"{path}: {meta['iterations']} LM iterations in {meta['train_seconds']:.1f} s, loss "
              f"{meta['loss_initial']:.4g} -> {meta['loss_final']:.4g}, RMS tracking error over "
              f"{len(meta['runs'])} runs {meta['rms_tracking_error_untrained_m'] * 100:.2f} cm untrained -> "
              f"{meta['rms_tracking_error_m'] * 100:.2f} cm")


if __name__ == "__main__":
    main()
