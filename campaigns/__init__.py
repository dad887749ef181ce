"""The shipped campaign specs (TOML), installed as the package ``auv_sim.campaigns`` so that a
regular install finds them by name (``auv-sim campaign run paper-robustness``)."""
