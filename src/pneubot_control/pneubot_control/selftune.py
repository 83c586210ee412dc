r"""Self-tuning pole placement of one joint: recursive least squares plus redesign, with safeguards.

After Richardson, Plummer and Brown, "Self-tuning control of a low-friction
pneumatic actuator under the influence of gravity", IEEE Trans. Control
Systems Technology 9(2), 2001: the joint's ARX model is identified online and
the pole-placement (RST) controller is re-designed from it.  The model is
:class:`~pneubot_control.sysid.ArxModel`'s,

.. math::

    A(q^{-1})\,y_k = q^{-d} B(q^{-1})\,u_k + c + e_k ,

with an optional constant :math:`c` (``offset``): a load the feed-forward
does not balance (a gravity residue) enters as a constant, the "external
force balancing term" of Richardson et al. (2001), estimated so that it does
not bias A and B.  The design is :func:`~pneubot_control.rst.design_rst`'s,
with the poles, demand filter and auxiliary poles of the initial design.

Estimator (Astrom & Wittenmark, *Adaptive Control*, 2nd ed., 1995, Sec. 2.2,
recursive least squares with exponential forgetting :math:`\lambda`):

.. math::

    K_k = \frac{P_{k-1}\varphi_k}{\lambda + \varphi_k^\top P_{k-1}\varphi_k},\quad
    \hat\vartheta_k = \hat\vartheta_{k-1} + K_k\,(y_k - \varphi_k^\top\hat\vartheta_{k-1}),\quad
    P_k = \frac{(I - K_k\varphi_k^\top) P_{k-1}}{\lambda}.

Safeguards, each with its rule:

1. **Excitation** (conditional updating, Astrom & Wittenmark 1995, Sec. 11.2):
   the information matrix of the scaled regressor over the last N =
   ``excitation_memory`` samples, :math:`\mathcal{R}_k = (1 - 1/N)
   \mathcal{R}_{k-1} + D\varphi_k\varphi_k^\top D / N` (D divides the
   angles by ``scale_rad`` and the inputs by ``scale_v``), must have its
   smallest eigenvalue at least ``min_excitation``.  With the defaults
   (N = 100 samples, the memory of lambda = 0.99; 10 mrad, 10 mV, 0.01): over
   the last N samples every direction of the regressor moved by at
   least 1 mrad or 1 mV RMS, twice the simulator's potentiometer noise.
   Otherwise :math:`\hat\vartheta` and P are frozen: no update, so no
   covariance wind-up (P / lambda grows without excitation) and no drift of
   the estimate on noise.  On the batch simulator, joint3 under the shipped
   pole placement gives 1e-5 at rest, 1.3e-3 tracking a 0.1 rad sine (whose
   least-squares model is wrong: B(1) three times too large) and 0.07-0.1 on
   +-0.05 rad steps every 0.5 s (a model within 13 % of the PRBS one).
2. **Covariance bound**: trace(P) is held at or below ``max_trace``
   (scaled down when above).  :meth:`RecursiveArx.reset_covariance` resets
   P to :math:`p_0 I` (covariance resetting).
3. **Model checks** before a redesign: every root of A within
   ``1 + integrator_tolerance`` of the origin (the joint's integrator may sit
   on the unit circle), every root but the largest at most ``max_lag_pole``;
   :math:`B(1) > 0` rad/V (the joint's gain sign) and within ``gain_ratio``
   times the initial model's :math:`B(1)`; and the design succeeds with its
   closed-loop poles inside the unit circle.  A refused model leaves the
   last good design in force; the reason is counted in
   :attr:`AdaptiveRst.refusals`.
4. **Bumpless swap**: the new :class:`~pneubot_control.rst.RstController`
   takes over the loop's real past demands, measurements and outputs
   (:meth:`~pneubot_control.rst.RstController.take_over`); at the swap sample
   the old law's output is applied and the difference to the new law's is an
   output bias that decays by ``handover_decay`` per sample.

A redesign is tried every ``redesign_every`` samples, when the estimate has
moved since the last try: the check and design_rst cost 1-3 ms on this
machine, the update itself (a few 5 x 5 products and one symmetric eigenvalue
problem) about 0.1 ms.  With ``redesign_inline=False`` the owner runs
:meth:`AdaptiveRst.try_redesign` outside the control cycle instead.

Example
-------
>>> design = design_rst([-1.53, 0.53], [0.0447, 0.0722], 2, [0.5+0.1j, 0.5-0.1j], 0.01)
>>> ctl = AdaptiveRst(design, SelfTuneConfig(), -0.12, 0.12)
>>> u = ctl.update(0.01, 0.0).u          # as RstController.update(demand, measured)
"""
from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from pneubot_control.errors import ControlConfigError, check_int_range, check_range
from pneubot_control.rst import RstController, RstDesign, design_rst
from pneubot_control.sysid import ArxModel

__all__ = ['SelfTuneConfig', 'RecursiveArx', 'check_model', 'AdaptiveRst']


@dataclass(frozen=True)
class SelfTuneConfig:
    """Settings of the self-tuner (see the module docstring for each rule).

    Attributes
    ----------
    forgetting : float
        :math:`\\lambda` in (0, 1]; memory about 1/(1 - lambda) samples (0.99: 1 s at 100 Hz).
    p0 : float
        Initial covariance :math:`p_0 I` around the initial model, > 0.
    offset : bool
        Estimate the constant term c.
    scale_rad, scale_v : float
        Regressor scales of the excitation measure (rad, V), > 0.
    min_excitation : float
        Bound on the scaled information matrix's smallest eigenvalue, >= 0.
    excitation_memory : int
        Samples N over which the information matrix averages (weight 1 - 1/N), >= 2.
    max_trace : float
        Bound on trace(P), > 0.
    redesign_every : int
        Samples between redesign attempts, >= 1.
    redesign_inline : bool
        Try the redesign inside :meth:`AdaptiveRst.update` (True), or leave it to the
        owner, who calls :meth:`AdaptiveRst.try_redesign` outside the control cycle
        (a worker or a slower timer) when :attr:`AdaptiveRst.redesign_due` is set; the
        design is swapped in at the next update either way.
    integrator_tolerance : float
        Largest root of A at most 1 + this (dimensionless), in [0, 0.2].
    max_lag_pole : float
        The other roots of A at most this, in (0, 1).
    gain_ratio : tuple of float
        Allowed B(1) / B0(1) of the initial model, 0 < low < 1 < high.
    handover_decay : float
        Per-sample decay of the swap's output bias, in [0, 1).
    """

    forgetting: float = 0.99
    p0: float = 10.0
    offset: bool = True
    scale_rad: float = 0.01
    scale_v: float = 0.01
    min_excitation: float = 0.01
    excitation_memory: int = 100
    max_trace: float = 1e4
    redesign_every: int = 20
    redesign_inline: bool = True
    integrator_tolerance: float = 0.02
    max_lag_pole: float = 0.99
    gain_ratio: tuple = (0.5, 2.0)
    handover_decay: float = 0.9

    def validate(self):
        """Check every field; return ``self`` (raises :class:`ControlConfigError`)."""
        check_range('selftune.forgetting', self.forgetting, '', 0.0, 1.0, low_inclusive=False)
        check_range('selftune.p0', self.p0, '', 0.0, low_inclusive=False)
        check_range('selftune.scale_rad', self.scale_rad, 'rad', 0.0, low_inclusive=False)
        check_range('selftune.scale_v', self.scale_v, 'V', 0.0, low_inclusive=False)
        check_range('selftune.min_excitation', self.min_excitation, '', 0.0)
        check_int_range('selftune.excitation_memory', self.excitation_memory, 'samples', 2)
        check_range('selftune.max_trace', self.max_trace, '', 0.0, low_inclusive=False)
        check_int_range('selftune.redesign_every', self.redesign_every, 'samples', 1)
        check_range('selftune.integrator_tolerance', self.integrator_tolerance, '', 0.0, 0.2)
        check_range('selftune.max_lag_pole', self.max_lag_pole, '', 0.0, 1.0,
                    low_inclusive=False, high_inclusive=False)
        low, high = (float(x) for x in self.gain_ratio)
        if not (0.0 < low < 1.0 < high and math.isfinite(high)):
            raise ControlConfigError(f'selftune.gain_ratio = {tuple(self.gain_ratio)!r}: allowed '
                                     '(low, high) with 0 < low < 1 < high (dimensionless)')
        check_range('selftune.handover_decay', self.handover_decay, '', 0.0, 1.0,
                    high_inclusive=False)
        return self


class RecursiveArx:
    """Recursive least squares of an ARX model with forgetting, conditional updating and a bound.

    Call :meth:`observe` with the output measured at sample k, then
    :meth:`push_input` with the input applied at k (the regressor of sample
    k needs inputs up to k - d only, d >= 1, so a controller can compute u_k
    after the estimator has seen y_k).

    Parameters
    ----------
    na, nb, delay : int
        Model structure (``na >= 1``, ``nb >= 1``, ``delay >= 1``).
    config : SelfTuneConfig
    theta0 : sequence of float, optional
        Initial :math:`[a_1 .. a_{na}, b_0 .. b_{nb-1}]` (and c when ``offset``;
        0 if left out).
    dt_s : float, optional
        Sample time stored in :meth:`model`.
    """

    def __init__(self, na, nb, delay, config, theta0=None, dt_s=None):
        self.na = check_int_range('na', na, '(model order)', 1)
        self.nb = check_int_range('nb', nb, '(model order)', 1)
        self.delay = check_int_range('delay', delay, 'samples', 1)
        self.cfg = config.validate()
        self.dt_s = dt_s
        self.n_par = self.na + self.nb + (1 if config.offset else 0)
        theta = np.zeros(self.n_par)
        if theta0 is not None:
            t0 = np.asarray(theta0, dtype=float).ravel()
            if t0.size not in (self.na + self.nb, self.n_par) or not np.all(np.isfinite(t0)):
                raise ControlConfigError(f'theta0 = {t0.tolist()}: allowed {self.na + self.nb} '
                                         f'or {self.n_par} finite values (a, b[, c])')
            theta[:t0.size] = t0
        self.theta = theta
        self._scale = np.concatenate([np.full(self.na, 1.0 / config.scale_rad),
                                      np.full(self.nb, 1.0 / config.scale_v),
                                      np.ones(self.n_par - self.na - self.nb)])
        self.reset_covariance()
        self.reset_signals(0.0, 0.0)
        self.n_updates = 0

    def reset_covariance(self):
        """Covariance resetting: :math:`P = p_0 I`."""
        self.P = self.cfg.p0 * np.eye(self.n_par)

    def reset_signals(self, measured, u_out=0.0):
        """Restart the signal history at rest (y = ``measured``, u = ``u_out``); forget the excitation."""
        self._y = [float(measured)] * self.na
        self._u = [float(u_out)] * (self.delay + self.nb - 1)
        self.info = np.zeros((self.n_par, self.n_par))
        self.excitation = 0.0
        self.excited = False

    def regressor(self):
        """:math:`\\varphi_k = [-y_{k-1} .. -y_{k-na}, u_{k-d} .. u_{k-d-nb+1} (, 1)]`."""
        phi = [-v for v in self._y] + self._u[self.delay - 1:self.delay - 1 + self.nb]
        if self.cfg.offset:
            phi.append(1.0)
        return np.array(phi)

    def observe(self, y_k):
        """Take the output measured at sample k; update while excited. Returns ``excited``."""
        cfg = self.cfg
        y_k = float(y_k)
        phi = self.regressor()
        z = phi * self._scale
        w = 1.0 / cfg.excitation_memory
        self.info = (1.0 - w) * self.info + w * np.outer(z, z)
        self.excitation = float(np.linalg.eigvalsh(self.info)[0])
        self.excited = self.excitation >= cfg.min_excitation
        if self.excited and math.isfinite(y_k):
            p_phi = self.P @ phi
            gain = p_phi / (cfg.forgetting + phi @ p_phi)
            self.theta = self.theta + gain * (y_k - phi @ self.theta)
            P = (self.P - np.outer(gain, p_phi)) / cfg.forgetting
            P = 0.5 * (P + P.T)
            trace = float(np.trace(P))
            if trace > cfg.max_trace:
                P *= cfg.max_trace / trace
            self.P = P
            self.n_updates += 1
        if math.isfinite(y_k):
            self._y = [y_k] + self._y[:-1]
        return self.excited

    def push_input(self, u_k):
        """Take the input applied at sample k (V)."""
        if self._u:
            self._u = [float(u_k)] + self._u[:-1]

    @property
    def offset(self):
        """The constant c (rad per sample; 0 without ``offset``)."""
        return float(self.theta[-1]) if self.cfg.offset else 0.0

    def model(self):
        """The estimate as an :class:`~pneubot_control.sysid.ArxModel` (c left out)."""
        return ArxModel(a=self.theta[:self.na].copy(),
                        b=self.theta[self.na:self.na + self.nb].copy(),
                        delay=self.delay, dt_s=self.dt_s)


def check_model(model, config, nominal_gain):
    """Return None if ``model`` passes safeguard 3 (poles, gain), else the reason.

    The reason reads ``'<kind>: <detail>'`` with kind one of ``unstable``,
    ``second root near the unit circle``, ``wrong gain sign``, ``gain out of
    range``, ``not finite`` (and ``design failed`` from
    :meth:`AdaptiveRst.try_redesign`).

    Parameters
    ----------
    model : ArxModel
    config : SelfTuneConfig
    nominal_gain : float
        B(1) of the initial model (rad/V), > 0.
    """
    roots = np.sort(np.abs(np.roots(model.A)))[::-1] if len(model.a) else np.zeros(0)
    if not np.all(np.isfinite(roots)):
        return 'not finite: A has non-finite roots'
    if roots.size and roots[0] > 1.0 + config.integrator_tolerance:
        return (f'unstable: A has a root of magnitude {roots[0]:.4f} > '
                f'{1.0 + config.integrator_tolerance:g}')
    if roots.size > 1 and roots[1] > config.max_lag_pole:
        return (f'second root near the unit circle: A has a second root of magnitude '
                f'{roots[1]:.4f} > {config.max_lag_pole:g} (only the integrator may sit there)')
    gain = float(np.sum(model.b))
    if not gain > 0.0:
        return f'wrong gain sign: B(1) = {gain:.4g} rad/V, allowed > 0'
    low, high = config.gain_ratio
    ratio = gain / nominal_gain
    if not low <= ratio <= high:
        return (f'gain out of range: B(1) = {gain:.4g} rad/V is {ratio:.3g} times the initial; '
                f'allowed [{low:g}, {high:g}]')
    return None


class AdaptiveRst:
    """A self-tuning RST controller with the interface of :class:`~pneubot_control.rst.RstController`.

    ``update(demand, measured) -> RstOutput`` and ``reset(measured, u_out,
    demand)`` as RstController; ``u_min``, ``u_max`` set the clamp (the servo
    sets them every sample).  The estimator identifies the loop from the
    controller's own output (the torque-linear U_des the servo's
    feed-forward is added to) to the measured angle.

    Parameters
    ----------
    design : RstDesign
        Initial design; its plant is the initial model, and its poles,
        demand filter and integral setting are kept for every redesign.
    config : SelfTuneConfig
    u_min, u_max : float
        Output clamp (V).
    antiwindup : bool

    Attributes
    ----------
    estimator : RecursiveArx
    redesigns : int
        Designs swapped in.
    refusals : collections.Counter
        Per reason (``'not excited'`` is not counted: no redesign is tried).
    last_refusal : str or None
    redesign_due : bool
        The estimate moved and excitation is sufficient: a redesign may be tried.
    """

    def __init__(self, design, config, u_min=-math.inf, u_max=math.inf, antiwindup=True):
        if not isinstance(design, RstDesign):
            raise ControlConfigError(f'design = {design!r}: must be an RstDesign from design_rst()')
        self.cfg = config.validate()
        self.antiwindup = bool(antiwindup)
        self.design = design
        self.controller = RstController(design, u_min, u_max, antiwindup)
        self.nominal_gain = float(np.sum(design.b))
        if not self.nominal_gain > 0.0:
            raise ControlConfigError(f'design.b = {design.b.tolist()} rad/V: B(1) = '
                                     f'{self.nominal_gain:g}; allowed > 0 (the joint gain sign)')
        self.estimator = RecursiveArx(len(design.a), len(design.b), design.delay, config,
                                      np.concatenate([design.a, design.b]), design.dt_s)
        self.redesigns = 0
        self.refusals = Counter()
        self.last_refusal = None
        self._pending = None
        self.redesign_due = False
        self._since = 0
        self._updates_at_design = 0
        depth = max(len(design.T), len(design.S), len(design.R), len(design.Ao)) + 4
        self._past = deque(maxlen=depth)        # (demand, measured, output), most recent last
        self.reset(0.0, 0.0)

    @property
    def u_min(self):
        return self.controller.u_min

    @u_min.setter
    def u_min(self, value):
        self.controller.u_min = float(value)

    @property
    def u_max(self):
        return self.controller.u_max

    @u_max.setter
    def u_max(self, value):
        self.controller.u_max = float(value)

    def model(self):
        """The model of the design in force (ArxModel)."""
        return ArxModel(self.design.a.copy(), self.design.b.copy(), self.design.delay,
                        dt_s=self.design.dt_s)

    def reset(self, measured, u_out=0.0, demand=None):
        """As :meth:`RstController.reset`; the estimate is kept, the signal history restarts."""
        self.controller.bias_decay = float(np.max(np.abs(self.design.poles)))
        self.controller.reset(measured, u_out, demand=demand)
        self.estimator.reset_signals(measured, u_out)
        self._pending = None
        self._past.clear()

    def _design_from(self, model):
        d = self.design
        return design_rst(model.a, model.b, model.delay, d.poles, d.dt_s,
                          demand_filter_hz=d.demand_filter_hz,
                          demand_filter_order=d.demand_filter_order, integral=d.integral,
                          auxiliary_poles=d.auxiliary_poles, error_feedback=d.error_feedback)

    def try_redesign(self):
        """Check the current estimate and design from it; returns the reason if refused, else None.

        A design that passes is swapped in bumplessly at the next :meth:`update`.
        """
        self.redesign_due = False
        model = self.estimator.model()
        reason = check_model(model, self.cfg, self.nominal_gain)
        if reason is None:
            try:
                design = self._design_from(model)
            except ControlConfigError as exc:
                reason = f'design failed: {exc}'
            else:
                if np.max(np.abs(design.closed_loop_poles()), initial=0.0) >= 1.0:
                    reason = 'design failed: closed-loop poles outside the unit circle'
        if reason is not None:
            self.refusals[reason.split(':')[0]] += 1
            self.last_refusal = reason
            return reason
        self._pending = design
        return None

    def update(self, demand, measured):
        """One sample: estimate, maybe redesign, control. Returns :class:`RstOutput` (V)."""
        est = self.estimator
        est.observe(measured)
        self._since += 1
        if self._since >= self.cfg.redesign_every:
            self._since = 0
            if est.excited and est.n_updates > self._updates_at_design:
                self._updates_at_design = est.n_updates
                self.redesign_due = True
        if self.redesign_due and self.cfg.redesign_inline:
            self.try_redesign()
        out = self.controller.update(demand, measured)
        if self._pending is not None and self._past:
            new = RstController(self._pending, self.controller.u_min, self.controller.u_max,
                                self.antiwindup)
            past = list(reversed(self._past))
            new.take_over([p[0] for p in past], [p[1] for p in past], [p[2] for p in past])
            mine = new.update(demand, measured)
            # The old law's output goes out now; the new law takes over as the bias decays.
            new.bias_decay = self.cfg.handover_decay
            new.add_output_bias((out.u - mine.u) * new.bias_decay)
            self.controller, self.design = new, self._pending
            self.redesigns += 1
            self._pending = None
        est.push_input(out.u)
        self._past.append((float(demand), float(measured), out.u))
        return out
