"""The session report's "Movement quality" section on synthetic sessions whose movements are known.

The sessions (synthetic_session.py) hold an extend-and-retract reference of four minimum-jerk movements,
a constant impedance offset (3, 4) mm and error (1, 2) mm, and a constant 2 N outward push.
"""
import json
import math

import numpy as np
import pytest

from pneubot_session.report import FIGURES, compute_numbers, load_session, make_report
from synthetic_session import BOUNDS, ERROR, OFFSET, PUSH_N, type_registry, write_therapy_session


@pytest.fixture(scope='module')
def types():
    return type_registry()


@pytest.fixture(scope='module')
def report(tmp_path_factory, types):
    session = write_therapy_session(tmp_path_factory.mktemp('mq') / 'P0042-therapy', types)
    return make_report(session, progress=False)


def test_the_report_cuts_the_four_movements_and_measures_them(report):
    mq = report.numbers['movement']
    assert mq['reference_source'] == '/therapy/reference'
    rows = mq['movements']
    assert [m['index'] for m in rows] == [1, 2, 3, 4]
    assert [(m['start_s'], m['end_s']) for m in rows] == [(pytest.approx(a, abs=0.011), pytest.approx(b, abs=0.011))
                                                         for a, b in BOUNDS]
    for k, m in enumerate(rows):
        assert m['peak_speed_m_per_s'] == pytest.approx(1.875 * 0.2 / 2.0, rel=2e-3)
        assert m['movement_time_s'] == pytest.approx(0.881131 * 2.0, abs=0.011)
        assert m['sparc'] == pytest.approx(-1.406, abs=3e-3)
        assert m['speed_peaks'] == 1 and m['path_length_ratio'] == pytest.approx(1.0, abs=1e-6)
        assert m['range_y_m'] == pytest.approx(0.2, rel=1e-6)
        assert m['impedance_error_rms_m'] == pytest.approx(float(np.linalg.norm(ERROR)), rel=1e-6)
        assert m['tracking_error_worst_m'] == pytest.approx(float(np.linalg.norm(OFFSET + ERROR)), rel=1e-6)
        assert m['force_rms_n'] == pytest.approx(PUSH_N) and m['force_peak_n'] == pytest.approx(PUSH_N)
        # the 2 N push along +y does 0.4 J of work on every extension and -0.4 J on every retraction
        if k % 2 == 0:
            assert (m['work_assisting_j'], m['patient_work_share']) == (pytest.approx(0.4, rel=2e-3), 1.0)
        else:
            assert (m['work_resisting_j'], m['patient_work_share']) == (pytest.approx(-0.4, rel=2e-3), 0.0)
    agg = mq['aggregate']
    assert agg['movements'] == 4
    assert agg['sparc_mean'] == pytest.approx(-1.406, abs=3e-3)
    assert agg['impedance_error_rms_mm'] == pytest.approx(1e3 * float(np.linalg.norm(ERROR)), rel=1e-6)
    assert agg['tracking_error_rms_mm'] == pytest.approx(1e3 * float(np.linalg.norm(OFFSET + ERROR)), rel=1e-6)
    assert agg['range_y_mm'] == pytest.approx(200.0, rel=1e-6) and agg['hull_area_cm2'] == pytest.approx(0.0)
    assert agg['patient_work_share'] == pytest.approx(0.5, rel=3e-3)
    assert 'movement quality' not in report.numbers['unavailable']


def test_report_md_has_the_movement_table_and_the_aggregate(report):
    md = report.markdown.read_text()
    section = md.split('## Movement quality')[1].split('\n## ')[0]
    assert '4 movements, cut from /therapy/reference' in section
    table = [line for line in section.splitlines() if line.startswith('| ') and line[2].isdigit()]
    assert len(table) == 4 and table[0].startswith('| 1 | 0.50 | 2.50 |')
    assert '| `sparc_mean` | -1.40' in section and '| `patient_work_share` | 0.5' in section
    assert 'Balasubramanian' in section
    js = json.loads(report.json.read_text())
    assert js['movement']['aggregate']['movements'] == 4
    assert js['figures'] == sorted(FIGURES)
    png = report.out_dir / 'speed.png'
    assert png.is_file() and png.stat().st_size > 20_000 and ']({})'.format('speed.png') in md


def test_a_session_without_therapy_says_so_in_the_section(tmp_path, types):
    held = write_therapy_session(tmp_path / 'held', types, therapy=False)
    rep = make_report(held, progress=False)
    assert rep.numbers['movement'] is None
    assert 'never moved' in rep.numbers['unavailable']['movement quality']
    section = rep.markdown.read_text().split('## Movement quality')[1].split('\n## ')[0]
    assert 'Not available: the therapy reference never moved' in section
    assert (rep.out_dir / 'speed.png').stat().st_size > 20_000
    # no reference topic at all (and no /admittance/state to take one from)
    bare = write_therapy_session(tmp_path / 'bare', types, topics=('/therapy/reference',))
    n = compute_numbers(load_session(bare, progress=False))
    assert n['movement'] is None and 'needs the end-point' in n['unavailable']['movement quality']


def test_a_session_with_tremor_is_less_smooth(tmp_path, types):
    n = compute_numbers(load_session(write_therapy_session(tmp_path / 'tremor', types, tremor_m=0.001), progress=False))
    agg = n['movement']['aggregate']
    assert agg['sparc_mean'] < -1.6 and agg['speed_peaks_mean'] > 1
    assert agg['dimensionless_jerk_mean'] > 10 * 666.0
    assert not math.isnan(agg['path_length_ratio_mean']) and agg['path_length_ratio_mean'] > 1.01


def test_the_report_names_the_force_calibration_of_the_session(tmp_path, types):
    """session.yaml's force_calibration (file, date, sha256) is named in report.md; none says none."""
    from pneubot_session.sessionmeta import SessionMeta
    session = write_therapy_session(tmp_path / 'cal', types)
    meta = SessionMeta.read(session)
    meta.force_calibration = {'file': '/data/force_cal.yaml', 'date': '2026-01-02T03:04:05Z',
                              'sha256': '0123456789abcdef' * 4}
    meta.write(session)
    md = make_report(session, progress=False).markdown.read_text()
    assert ('- force calibration: `/data/force_cal.yaml` of 2026-01-02T03:04:05Z (sha256 0123456789abcdef)'
            in md)
    plain = write_therapy_session(tmp_path / 'plain', types)
    assert '- force calibration: none' in make_report(plain, progress=False).markdown.read_text()
