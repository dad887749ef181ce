"""The common reference prefilter: any controller can be given the depth command through the same
filter, the design's default reference model (controllers/reference_model.py), so that a baseline
and a model follower see the same smooth command. Off unless a scenario asks for it
(``[controller] prefilter = "reference"``); metrics stay measured against the raw command.

The filter's step is written once, :func:`_filter_step`, called by :class:`Prefiltered` and
:class:`PrefilteredBatch` with the primitives of controllers.base (``One``, ``Many``)."""

from __future__ import annotations

import numpy as np

from auv_sim.vehicle.linear import zoh

from .base import Controller, ControllerBatch, Many, One, matvec


def _filter_step(k, ops, depth_cmd_m):
    """The reference depth at this sample (returned), then the filter's state one period on (sums in
    controllers.base.matvec's order)."""
    k.cmd_f = ops.entry(k.x_f, 2)
    k.x_f = matvec(k.phi, k.x_f) + ops.sv(depth_cmd_m, k.gam)
    return k.cmd_f


class Prefiltered:
    """``inner`` fed with the command filtered by the reference model (am, bm), sampled exactly at
    the controller's period with the command held: the controller interface, delegated."""

    def __init__(self, inner: Controller, am: np.ndarray, bm: np.ndarray):
        self.inner = inner
        self.name, self.settings, self.model = inner.name, inner.settings, inner.model
        self.rate_hz, self.period_s, self.fin_limit_rad = inner.rate_hz, inner.period_s, inner.fin_limit_rad
        self.phi, gam = zoh(am, bm, inner.period_s)
        self.gam = gam[:, 0]
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self.x_f = np.zeros(len(self.gam))
        self.cmd_f = 0.0

    def control(self, t_s, x, depth_cmd_m):
        return self.inner.control(t_s, x, _filter_step(self, One, depth_cmd_m))

    def step(self, t_s, x, depth_cmd_m):
        return self.inner.step(t_s, x, _filter_step(self, One, depth_cmd_m))

    def telemetry(self):
        return {**self.inner.telemetry(), "cmd_filtered_m": self.cmd_f}

    def reference_depth(self):
        return self.inner.reference_depth()

    def frozen_feedback(self):
        return self.inner.frozen_feedback()

    def state_vector(self) -> np.ndarray:
        """[the filter's state (4), then the inner controller's state vector]."""
        return np.concatenate((self.x_f, self.inner.state_vector()))

    def load_state_vector(self, v) -> None:
        v = np.asarray(v, dtype=float)
        n = len(self.gam)
        self.x_f = v[:n].copy()
        self.inner.load_state_vector(v[n:])

    @classmethod
    def batch(cls, controllers: "list[Prefiltered]") -> "PrefilteredBatch":
        return PrefilteredBatch(controllers)


class PrefilteredBatch(ControllerBatch):
    """The prefilter over a batch, in front of the inner controllers' own batch."""

    def __init__(self, controllers):
        inner = [c.inner for c in controllers]
        self.inner = type(inner[0]).batch(inner)
        self.n, self.period_s, self.lim = self.inner.n, self.inner.period_s, self.inner.lim
        self.controllers = controllers
        self.phi = np.array([c.phi for c in controllers])
        self.gam = np.array([c.gam for c in controllers])
        self.reset()

    def reset(self):
        self.inner.reset()
        self.x_f = np.zeros(self.gam.shape)
        self.cmd_f = np.zeros(self.n)

    def control(self, t_s, x, depth_cmd_m):
        return self.inner.control(t_s, x, _filter_step(self, Many, depth_cmd_m))

    def telemetry(self):
        return {**self.inner.telemetry(), "cmd_filtered_m": self.cmd_f}

    def reference_depth(self):
        return self.inner.reference_depth()
