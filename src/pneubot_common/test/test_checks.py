"""The shared range checks: what they accept, and the message they refuse with."""

import math

import numpy as np
import pytest

from pneubot_common.checks import check_choice, check_int_range, check_range, format_interval, is_finite_number
from pneubot_common.errors import ConfigError, SafetyConfigError


def test_accepted_values_come_back_as_numbers():
    assert check_range('dt_s', 0.01, 's', 0.0, 1.0, low_inclusive=False) == 0.01
    assert check_range('k', np.float64(2.5), 'N/m', 0.0, 500.0) == 2.5
    assert check_range('u', 10, 'V', -10.0, 10.0) == 10.0            # closed ends belong
    assert check_int_range('n', 3.0, 'samples', 2) == 3
    assert check_choice('mode', 'a', ('a', 'b')) == 'a'


@pytest.mark.parametrize('call, text', [
    (lambda: check_range('kp', -1.0, 'V/rad', 0.0), 'kp = -1.0 V/rad: allowed range [0, inf) V/rad'),
    (lambda: check_range('n', 0, 's', 0.0, 1.0, low_inclusive=False), 'n = 0 s: allowed range (0, 1] s'),
    (lambda: check_range('gain', 1.0, '', 0.0, 1.0, high_inclusive=False), 'gain = 1.0: allowed range [0, 1)'),
    (lambda: check_range('dt_s', math.nan, 's', 0.0), 'dt_s = nan s is not a finite number: allowed range [0, inf) s'),
    (lambda: check_range('dt_s', 'fast', 's', 0.0), "dt_s = 'fast' s: not a number; allowed range [0, inf) s"),
    (lambda: check_range('on', True, '', 0.0, 2.0), 'on = True: not a number; allowed range [0, 2]'),
    (lambda: check_int_range('n', 1, 'samples', 2), 'n = 1 samples: allowed integers in [2, inf) samples'),
    (lambda: check_int_range('n', 2.5, '', 1, 10), 'n = 2.5: allowed integers in [1, 10]'),
    (lambda: check_choice('mode', 'c', ('a', 'b')), "mode = 'c': allowed values 'a', 'b'"),
])
def test_refusals_name_field_value_unit_and_range(call, text):
    with pytest.raises(ConfigError) as err:
        call()
    assert str(err.value) == text


def test_the_caller_chooses_the_error_class():
    with pytest.raises(SafetyConfigError):
        check_range('limits.force', -3.0, 'N', 0.0, 500.0, error=SafetyConfigError)


def test_interval_text_and_finite_numbers():
    assert format_interval(0.0, math.inf) == '[0, inf)'
    assert format_interval(-math.inf, 1.0, high_inclusive=False) == '(-inf, 1)'
    assert [is_finite_number(v) for v in (1, 2.5, np.int64(3), math.inf, math.nan, True, '1', None)] == \
        [True, True, True, False, False, False, False, False]
