"""Valve pairs: one control voltage per joint onto the two valves of its cylinder.

The paper's equilibrium-pressure scheme (docs/method.md, "The
robot"): each chamber of joint j's cylinder has a pressure-proportional
valve, and one control voltage :math:`u_j` drives both about the
equilibrium, one up and one down,

.. math:: V_{ext} = \\mathrm{clip}(V_{eq} + g u, V_{min}, V_{max}), \\qquad
          V_{ret} = \\mathrm{clip}(V_{eq} - g u, V_{min}, V_{max})

with :math:`V_{eq}` the valve input (V) that gives the equilibrium chamber
pressure and :math:`g` (V/V) the gain from the controller's units (about
+/-0.12 V full range, ``config/robot.yaml`` ``valves.u_limit_v``) onto the
valve's input swing.  For a valve with ``pa_per_volt`` Pa (gauge) per volt,
:math:`V_{eq} = (p_{eq} - p_{atm}) / k_p` and :math:`g = k_v / k_p` with the
robot model's pressure gain :math:`k_v` (Pa/V), so the driver's valves
reproduce the pressures the model (and the sim) assumes.

A pair is **saturated** when either valve was clamped; the effective
control voltage is then :math:`(V_{ext} - V_{ret}) / (2 g)`, the pressure
difference the pair really makes.  :math:`u = 0` on every joint, equal
chamber pressures at :math:`V_{eq}`, is the module's fallback (watchdog)
output and what the driver writes first after a reconnect.

No ROS here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from pneubot_common.checks import is_finite_number
from pneubot_driver.errors import DriverConfigError

__all__ = ['ValvePair', 'ValveMapping', 'VALVE_INPUT_RANGE_V']

VALVE_INPUT_RANGE_V = (0.0, 10.0)


@dataclass
class ValvePair:
    """One joint's valves; field ``x`` is the parameter ``valves.<joint>.x``.

    Attributes
    ----------
    joint : str
    extend, retract : str
        Output channels (of ``io.outputs``) of the chamber that extends the
        cylinder for positive u (V_eq + g u) and of the other (V_eq - g u).
    v_eq : float
        Equilibrium valve input, V, within [v_min, v_max].
    gain : float
        g, V of valve input per V of control voltage, (0, 1000].
    v_min, v_max : float
        The valve's input range, V, within the valve's 0-10 V.
    """

    joint: str
    extend: str
    retract: str
    v_eq: float = 2.5
    gain: float = 20.0
    v_min: float = 0.0
    v_max: float = 10.0

    def validate(self) -> None:
        base = f'valves.{self.joint}'
        lo_ok, hi_ok = VALVE_INPUT_RANGE_V
        for name in ('v_min', 'v_max', 'v_eq', 'gain'):
            value = getattr(self, name)
            if isinstance(value, bool) or not is_finite_number(value):
                raise DriverConfigError(f'{base}.{name} = {value!r}: allowed a '
                                        'finite number')
        for name in ('v_min', 'v_max'):
            value = float(getattr(self, name))
            if not lo_ok <= value <= hi_ok:
                raise DriverConfigError(
                    f'{base}.{name} = {value!r} V: allowed range [{lo_ok:g}, '
                    f'{hi_ok:g}] V (the valve\'s 0-10 V input)')
        if not self.v_min < self.v_max:
            raise DriverConfigError(f'{base}.v_max = {self.v_max!r} V: allowed range '
                                    f'({self.v_min:g}, {hi_ok:g}] V (above v_min)')
        if not self.v_min <= self.v_eq <= self.v_max:
            raise DriverConfigError(f'{base}.v_eq = {self.v_eq!r} V: allowed range '
                                    f'[{self.v_min:g}, {self.v_max:g}] V '
                                    '(v_min to v_max)')
        if not 0.0 < self.gain <= 1000.0:
            raise DriverConfigError(f'{base}.gain = {self.gain!r} V/V: allowed '
                                    'range (0, 1000] V/V')
        if self.extend == self.retract:
            raise DriverConfigError(f'{base}.retract = {self.retract!r}: allowed an '
                                    'output channel other than valves.'
                                    f'{self.joint}.extend')


class ValveMapping:
    """All joints' valve pairs onto the backend's output vector.

    Parameters
    ----------
    pairs : sequence of ValvePair
        In joint order.
    outputs : sequence of str
        The backend's output channels (``io.outputs``); each must be the
        valve of exactly one pair.
    """

    def __init__(self, pairs: Sequence[ValvePair], outputs: Sequence[str]) -> None:
        self.pairs = list(pairs)
        outputs = list(outputs)
        owner = {}
        for p in self.pairs:
            p.validate()
            for role in ('extend', 'retract'):
                ch = getattr(p, role)
                if ch not in outputs:
                    raise DriverConfigError(
                        f'valves.{p.joint}.{role} = {ch!r}: allowed one of '
                        f'io.outputs {outputs}')
                if ch in owner:
                    raise DriverConfigError(
                        f'valves.{p.joint}.{role} = {ch!r}: already the valve of '
                        f'{owner[ch]}; allowed each output once')
                owner[ch] = f'valves.{p.joint}.{role}'
        unused = [c for c in outputs if c not in owner]
        if unused:
            raise DriverConfigError(
                f'io.outputs channel {unused[0]!r} drives no valve; allowed only '
                'channels named by valves.<joint>.extend/retract')
        self.n_outputs = len(outputs)
        self._ext = np.array([outputs.index(p.extend) for p in self.pairs])
        self._ret = np.array([outputs.index(p.retract) for p in self.pairs])
        self._v_eq = np.array([p.v_eq for p in self.pairs], dtype=float)
        self._g = np.array([p.gain for p in self.pairs], dtype=float)
        self._lo = np.array([p.v_min for p in self.pairs], dtype=float)
        self._hi = np.array([p.v_max for p in self.pairs], dtype=float)

    @property
    def gains(self) -> np.ndarray:
        return self._g.copy()

    def pair_volts(self, u: np.ndarray) -> tuple:
        """(V_ext, V_ret, saturated) per joint for control voltages ``u`` (V)."""
        u = np.asarray(u, dtype=float)
        raw_e = self._v_eq + self._g * u
        raw_r = self._v_eq - self._g * u
        v_e = np.clip(raw_e, self._lo, self._hi)
        v_r = np.clip(raw_r, self._lo, self._hi)
        saturated = (v_e != raw_e) | (v_r != raw_r)
        return v_e, v_r, saturated

    def outputs(self, u: np.ndarray) -> tuple:
        """The output vector (V, in ``io.outputs`` order), the per-joint
        saturation flags and the effective control voltages (V)."""
        v_e, v_r, saturated = self.pair_volts(u)
        out = np.empty(self.n_outputs)
        out[self._ext] = v_e
        out[self._ret] = v_r
        u_eff = (v_e - v_r) / (2.0 * self._g)
        return out, saturated, u_eff

    def safe_outputs(self) -> np.ndarray:
        """The outputs for u = 0 on every joint: equal chamber pressures."""
        return self.outputs(np.zeros(len(self.pairs)))[0]

    def control_voltages(self, outputs_v: np.ndarray) -> np.ndarray:
        """The inverse for unclamped pairs: u = (V_ext - V_ret) / (2 g)."""
        out = np.asarray(outputs_v, dtype=float)
        return (out[self._ext] - out[self._ret]) / (2.0 * self._g)
