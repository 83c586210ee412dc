"""config/identify.yaml: the settings behind each shipped model, and what identify and the bench take from it."""
import numpy as np
import pytest
import yaml

from pneubot_bench.identify_cli import main as identify_main
from pneubot_bench.identify_config import JOINTS, load_identify_config
from pneubot_bench.joint_experiments import identify_joint
from pneubot_control.errors import ControlConfigError
from pneubot_description.paths import resource_path


@pytest.fixture(scope='module')
def shipped_models():
    with open(resource_path('config', 'servo.yaml'), encoding='utf-8') as f:
        return yaml.safe_load(f)['pneubot_servo']['ros__parameters']['pole_placement']


def test_the_orders_of_each_joint_are_those_of_its_shipped_model(shipped_models):
    cfg = load_identify_config()
    for j in JOINTS:
        s, m = cfg.shipped[j], shipped_models[j]
        assert (s.na, s.nb, s.delay) == (len(m['a']), len(m['b']), m['delay']), j
    assert (cfg.paper_joint, cfg.paper.na, cfg.paper.nb, cfg.paper.delay) == ('joint3', 2, 1, 2)   # Eq. (1)


@pytest.mark.parametrize('joint', JOINTS)
def test_the_shipped_settings_give_the_shipped_model_to_its_four_decimals(shipped_models, joint):
    s = load_identify_config().shipped[joint]
    m = identify_joint(joint, amplitude_v=s.amplitude_v, duration_s=s.duration_s, seed=s.seed, na=s.na, nb=s.nb,
                       delay=s.delay, min_hold=s.hold).model
    np.testing.assert_array_equal(np.round(m.a, 4), shipped_models[joint]['a'])
    np.testing.assert_array_equal(np.round(m.b, 4), shipped_models[joint]['b'])


def test_identify_takes_its_defaults_from_the_paper_entry_and_shipped_from_the_joints(capsys):
    assert identify_main(['--plot', '']) == 0
    out = capsys.readouterr().out
    assert 'joint3, PRBS ±0.04 V (levels of 3 samples or more) for 20 s' in out
    assert 'here a1 -1.7591, a2 +0.7589, b 0.0859' in out
    assert identify_main(['--joint', 'joint3', '--shipped', '--plot', '', '--duration', '5']) == 0
    out = capsys.readouterr().out
    assert 'joint3, PRBS ±0.02 V (levels of 1 samples or more) for 5 s' in out    # an option still overrides


def _write(tmp_path, change):
    with open(resource_path('config', 'identify.yaml'), encoding='utf-8') as f:
        doc = yaml.safe_load(f)
    change(doc['pneubot_identify'])
    path = tmp_path / 'identify.yaml'
    path.write_text(yaml.safe_dump(doc), encoding='utf-8')
    return path


def test_a_setting_out_of_range_is_refused_with_its_field_value_and_range(tmp_path):
    with pytest.raises(ControlConfigError, match=r'shipped.joint2.amplitude_v = 0.5 V: allowed range \(0, 0.12\] V'):
        load_identify_config(_write(tmp_path, lambda d: d['shipped']['joint2'].update(amplitude_v=0.5)))
    with pytest.raises(ControlConfigError, match=r'paper.hold = 0 samples: allowed integers in \[1, 50\]'):
        load_identify_config(_write(tmp_path, lambda d: d['paper'].update(hold=0)))
    with pytest.raises(ControlConfigError, match='shipped.joint1: nb missing'):
        load_identify_config(_write(tmp_path, lambda d: d['shipped']['joint1'].pop('nb')))
    with pytest.raises(ControlConfigError, match='one entry per joint'):
        load_identify_config(_write(tmp_path, lambda d: d['shipped'].pop('joint3')))
