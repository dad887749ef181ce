"""The vehicle models (MJCF and meshes), installed as the package ``auv_sim.models``."""
