"""The command timeout counted in samples (SafetySupervisor with ``period_s``, as the sim and driver run it).

A dead controller still stops the robot within timeouts.command (5 samples at 100 Hz); a cycle
that itself came late, because the whole machine stalled, leaves no sample unanswered and stops
nothing; a command is stale when it answers none of the last 5 samples, whatever its age in
seconds.
"""
import numpy as np
import pytest

from pneubot_common.errors import SafetyConfigError
from pneubot_common.safety import SafetyConfig, SafetyInputs, SafetyState, SafetySupervisor, make_float_voltage

NAMES = ['joint1', 'joint2', 'joint3']
DT = 0.01
U_CMD = [0.01, -0.02, 0.03]
FLOAT = make_float_voltage(lambda q: np.zeros(3), np.full(3, 0.03))


class SampledLoop:
    """The sim's order: sample k is published and stepped at t_k; its command arrives after."""

    def __init__(self):
        self.sup = SafetySupervisor(SafetyConfig(), NAMES, FLOAT, period_s=DT)
        self.t = 0.0
        self.last_t = None

    def step(self, late=False):
        out = self.sup.step(SafetyInputs(now_s=self.t, q=np.zeros(3), qd_est=np.zeros(3),
                                         endpoint_xy=np.array([0.0, 0.5]), force_n=np.zeros(3),
                                         late=late, sample_stamp_s=self.t))
        self.last_t = self.t
        return out

    def answer(self, stamp=None, delay_s=0.003):
        """The command answering sample ``stamp`` (default: the newest), arriving ``delay_s`` later."""
        stamp = self.last_t if stamp is None else stamp
        arrival = self.t + delay_s
        return self.sup.on_command(arrival, stamp, U_CMD, 0.0, NAMES, stamp_now_s=arrival)

    def advance(self, dt=DT):
        self.t = round(self.t + dt, 9)

    def start(self):
        for _ in range(3):
            self.step()
            self.answer()
            self.advance()
        ok, msg = self.sup.reset(self.t)
        assert ok, msg
        for _ in range(3):
            assert self.step().state == SafetyState.OK
            self.answer()
            self.advance()
        return self


def test_a_dead_controller_latches_after_five_unanswered_samples():
    loop = SampledLoop().start()
    states = []
    for _ in range(10):
        states.append(loop.step())
        loop.advance()
    k = next(i for i, o in enumerate(states) if o.state == SafetyState.PROTECTIVE_STOP)
    out = states[k]
    assert k == 5, [o.state for o in states]                 # samples 0..4 unanswered, latched at the 6th
    assert out.reason.startswith('no valve command for') and '5 samples unanswered' in out.reason
    assert out.source == 'watchdog'
    # The last command arrived 3 ms after its sample; the latch comes 6 samples after that sample:
    # 57 ms, as the wall-clock timeout of 50 ms gave (at the first cycle past it).
    assert 'no valve command for 57 ms' in out.reason


def test_a_stall_of_the_whole_machine_leaves_no_sample_unanswered():
    loop = SampledLoop().start()
    loop.step()                   # sample k ...
    loop.advance(0.120)           # ... then nothing runs for 120 ms: its command comes after the stall
    v = loop.answer(delay_s=0.0)
    assert v.accepted, v.reason   # 120 ms old, but it answers the newest sample
    out = loop.step(late=True)
    assert out.state == SafetyState.OK, out.reason
    loop.answer()
    loop.advance()
    assert loop.step().state == SafetyState.OK


def test_a_command_for_a_sample_six_samples_back_is_stale():
    loop = SampledLoop().start()
    stamps = []
    for _ in range(6):
        loop.step()
        stamps.append(loop.last_t)
        loop.answer()
        loop.advance()
    loop.step()
    old = loop.answer(stamp=stamps[0])          # the last 5 samples are stamps[2:] and the newest
    assert not old.accepted and old.stale_stamp
    assert 'older than the last 5 samples' in old.reason
    ahead = loop.answer(stamp=loop.last_t + DT)
    assert not ahead.accepted and ahead.stale_stamp and 'after the newest sample' in ahead.reason
    inside = loop.answer(stamp=loop.last_t)
    assert inside.accepted


def test_reset_refused_while_samples_go_unanswered():
    loop = SampledLoop().start()
    assert loop.sup.stop('test', 'service', now_s=loop.t) is None
    for _ in range(6):
        loop.step()
        loop.advance()
    ok, msg = loop.sup.reset(loop.t)
    assert not ok and 'samples unanswered' in msg
    loop.step()
    loop.answer()
    ok, msg = loop.sup.reset(loop.t)
    assert ok, msg


@pytest.mark.parametrize('period', [0.0, -0.01, float('nan'), 2.0])
def test_the_period_is_checked(period):
    with pytest.raises(SafetyConfigError, match='period_s'):
        SafetySupervisor(SafetyConfig(), NAMES, FLOAT, period_s=period)
