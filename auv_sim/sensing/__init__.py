"""Sensors and state estimation: what a controller is given instead of the true depth-plane state.

``specs``: the scenario's [sensors] and [estimator] tables and the presets (``ideal``, ``remus100``);
``sensors``: the sensor models over a batch of episodes (rate, sample-and-hold, noise, bias, lag,
resolution, latency, dropouts); ``estimators``: the Kalman filter on the design model, the
complementary filter and the held raw measurements; ``pipeline``: the two together, as the engine's
``sense`` stage calls them, with their telemetry.
"""
