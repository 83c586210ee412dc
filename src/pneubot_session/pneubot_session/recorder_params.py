"""The recorder node's parameters (docs/design.md, "pneubot_recorder"), as one table.

Each row: name, default, description (with its unit), (low, high) or None. All are
read-only: a recording's settings do not change while it runs.
"""
from rclpy.parameter import Parameter

__all__ = ['RECORDER_PARAMETERS']

RECORDER_PARAMETERS = (
    ('out_dir', '', 'session folder; empty: sessions/<UTC date-time> in the working directory', None),
    ('split_s', 60.0, 'length of one bag split, s', (0.1, 86400.0)),
    ('storage', 'mcap', 'rosbag2 storage plugin: mcap or sqlite3', None),
    ('patient_id', '', 'pseudonymous patient id, e.g. P0042 (no names: see sessionmeta)', None),
    ('preset', '', 'impedance preset of the session, e.g. test1', None),
    ('trajectory', '', 'therapy trajectory of the session, e.g. extend_retract', None),
    ('force_calibration_file', '', 'force calibration in use (the admittance\'s), named in session.yaml; '
     'empty: none', None),
    ('mode', 'auto', 'sim, hardware, or auto (from the nodes in the graph)', None),
    ('autostart', True, 'start recording at once (else on recorder/start)', None),
    ('exclude', Parameter.Type.STRING_ARRAY,
     'regular expressions; a topic whose full name matches one is not recorded', None),
    ('include_hidden', False, 'also record hidden topics (a name part starting with _)', None),
    ('discovery_period_s', 0.5, 'graph polling period for new topics, s', (0.02, 60.0)),
    ('flush_s', 1.0, 'the open split is flushed to disk this often, s (0: per 1 MiB chunk)', (0.0, 3600.0)),
    ('queue_depth', 1000, 'subscription history depth per topic, messages (1 s at up to 1 kHz)', (1, 10000)),
)
