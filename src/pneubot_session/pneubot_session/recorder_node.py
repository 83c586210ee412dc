"""pneubot_recorder: record every topic of the graph into a session folder of rosbag2 splits.

Discovery polls the graph on a timer; each new topic with a publisher gets a raw
(serialised) subscription whose QoS matches its publishers, and its CDR bytes
go to the SessionWriter's queue (file I/O happens on the writer's thread).
Services ``recorder/start`` and ``recorder/stop`` (std_srvs/Trigger); SIGINT
and SIGTERM close the current split cleanly. ``recorder/status`` (latched; recorder_status.py)
says whether it records, for whom, for how long and how many bytes are on disk.
"""
import collections
import functools
import os
import re
import sys

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from std_srvs.srv import Trigger

from pneubot_common.node_support import create_draining_subscription, drain, latched_qos, run_node, steady_clock
from pneubot_msgs.msg import RecorderStatus
from pneubot_session.bags import GLOBAL_TOPICS     # recorded under a namespace too
from pneubot_session.bagwriter import STORAGES, BagWriterError, SessionWriter, TypeRegistry, match_offered_qos
from pneubot_session.record_qos import message_class, offered_qos, subscription_profile
from pneubot_session.recorder_params import RECORDER_PARAMETERS
from pneubot_session.recorder_status import STATUS_PERIOD_S, recorder_status
from pneubot_common.force_model import ForceModelError, load_force_calibration
from pneubot_session.sessionmeta import (
    SessionMeta, SessionMetaError, split_dirs, utc_iso, utc_stamp)

_MODES = ('auto', 'sim', 'hardware')


class RecorderNode(Node):
    """Records the graph; the writing is SessionWriter's, the node only discovers and forwards."""

    def __init__(self):
        super().__init__('pneubot_recorder')
        p = {}
        for name, default, text, limits in RECORDER_PARAMETERS:
            descriptor = ParameterDescriptor(description=text, read_only=True)
            if isinstance(default, float):
                descriptor.floating_point_range = [FloatingPointRange(from_value=limits[0], to_value=limits[1])]
            elif limits is not None:
                descriptor.integer_range = [IntegerRange(from_value=limits[0], to_value=limits[1], step=1)]
            p[name] = self.declare_parameter(name, default, descriptor).value
        p['exclude'] = p['exclude'] or []   # declared by type only: None until given
        if p['storage'] not in STORAGES:
            raise BagWriterError(f'storage = {p["storage"]!r} is not one of {", ".join(STORAGES)}')
        if p['mode'] not in _MODES:
            raise SessionMetaError(f'mode = {p["mode"]!r} is not one of {", ".join(_MODES)}')
        # Validates patient id, preset and trajectory now, not at the first recorder/start.
        self._meta = SessionMeta(patient_id=p['patient_id'] or None, preset=p['preset'],
                                 trajectory=p['trajectory'],
                                 mode=p['mode'] if p['mode'] != 'auto' else 'unknown',
                                 storage=p['storage'], split_s=float(p['split_s']),
                                 force_calibration=(load_force_calibration(p['force_calibration_file'])[1].to_dict()
                                                    if p['force_calibration_file'] else None))
        self._p = p
        try:
            self._exclude = [re.compile(x) for x in p['exclude'] if x]
        except re.error as err:
            raise BagWriterError(f'exclude = {p["exclude"]!r}: not a regular expression ({err})') from None
        self._out_dir = p['out_dir'] or os.path.join('sessions', utc_stamp())
        self._types = TypeRegistry()
        self._writer = None
        self._subs = {}
        self._transport_lost = collections.Counter()   # per topic, DDS message-lost events
        self._superseded = collections.Counter()       # the same on topics whose publishers keep 1
        self._skipped = {}
        self._error_logged = False
        self._all_matched = False
        self._timer = self.create_timer(p['discovery_period_s'], self._discover, clock=steady_clock())
        self.create_service(Trigger, 'recorder/start', self._on_start)
        self.create_service(Trigger, 'recorder/stop', self._on_stop)
        self._status_pub = self.create_publisher(RecorderStatus, 'recorder/status', latched_qos())
        self.create_timer(STATUS_PERIOD_S, lambda: self.recording and self.publish_status(), clock=steady_clock())
        if p['autostart']:
            self.start_recording()
        else:
            self.publish_status()

    def publish_status(self):
        """recorder/status now (latched): on start, stop and every STATUS_PERIOD_S while recording."""
        w, m = self._writer, self._meta
        written = w.report().total_written if w is not None else sum(c.get('written', 0) for c in m.topics.values())
        info = recorder_status(w is not None, m.patient_id, self._out_dir, m.start, m.end, written,
                               self.matched_summary() if w is not None else 'not recording')
        msg = RecorderStatus(recording=info.recording, patient_id=info.patient_id, session=info.session,
                             elapsed_s=info.elapsed_s, bytes_on_disk=info.bytes_on_disk,
                             messages_written=info.messages_written, note=info.note)
        msg.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(msg)

    # ------------------------------------------------------------------ recording
    @property
    def recording(self):
        return self._writer is not None

    def start_recording(self):
        """Open the session writer (continuing the split numbering in out_dir) and discover."""
        p = self._p
        self._writer = SessionWriter(self._out_dir, split_s=p['split_s'], storage=p['storage'],
                                     types=self._types, flush_s=p['flush_s'],
                                     clock=lambda: self.get_clock().now().nanoseconds)
        if self._meta.start is None:
            self._meta.start = utc_iso()   # wall clock; the bags are stamped by the node's clock
            self._meta.sim_time = bool(self.get_parameter('use_sim_time').value)
        self._meta.end = None
        self._meta.closed_cleanly = False
        self._meta.write(self._out_dir)
        self.get_logger().info(f'recording to {self._out_dir} ({p["storage"]}, splits of {p["split_s"]:g} s)')
        self._discover()
        self.publish_status()

    def stop_recording(self):
        """Unsubscribe, close the writer (the current split gets its metadata) and report the counts."""
        if self._writer is None:
            return None
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._subs.clear()
        self._skipped.clear()
        writer, self._writer = self._writer, None
        report = writer.close()
        meta = self._meta
        meta.end = utc_iso()
        meta.closed_cleanly = report.error is None
        meta.splits = [d.name for d in split_dirs(self._out_dir)]
        lost_in_transport, self._transport_lost = dict(self._transport_lost), collections.Counter()
        superseded, self._superseded = dict(self._superseded), collections.Counter()
        meta.add_counts(report.received, report.written, writer.topics, lost_in_transport, superseded)
        report.superseded = superseded
        meta.write(self._out_dir)
        report.lost_in_transport = lost_in_transport
        self._say(f'stopped recording to {self._out_dir}: {report.summary()}',
                  warn=bool(report.total_lost or report.error or any(lost_in_transport.values())))
        if self.context.ok():
            self.publish_status()
        return report

    def _say(self, text, warn=False):
        if self.context.ok():
            # rclpy refuses a change of severity at one call site: two call sites.
            if warn:
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)
        else:  # after SIGINT/SIGTERM the context is gone, and with it /rosout
            print(f'[{"WARN" if warn else "INFO"}] [{self.get_name()}]: {text}',
                  file=sys.stderr if warn else sys.stdout, flush=True)

    def close(self):
        """Stop recording if recording (idempotent); called from main after spin."""
        return self.stop_recording()

    # ------------------------------------------------------------------ discovery
    def _skip(self, topic, reason, level='info'):
        self._skipped[topic] = reason
        getattr(self.get_logger(), level)(f'not recording {topic}: {reason}')

    def _wanted(self, topic):
        if not self._p['include_hidden'] and any(part.startswith('_') for part in topic.split('/')):
            return False
        ns = self.get_namespace().rstrip('/')
        if ns and not topic.startswith(ns + '/') and topic not in GLOBAL_TOPICS:
            return False      # another graph's (several robots in one domain, docs/design.md)
        return not any(rx.fullmatch(topic) for rx in self._exclude)

    def _discover(self):
        writer = self._writer
        if writer is None:
            return
        # Pull whatever a subscription holds that its callback was not told of (node_support.drain):
        # its queue keeps queue_depth samples (1 s at 1 kHz), and this runs every discovery poll.
        for topic, sub in list(self._subs.items()):
            drain(sub, functools.partial(self._on_message, topic))
        if writer.error and not self._error_logged:
            self._error_logged = True
            self.get_logger().error(f'session writer failed: {writer.error}; messages are counted as lost')
        if self._meta.mode == 'unknown' and self._p['mode'] == 'auto':
            names = set(self.get_node_names())
            self._meta.mode = 'sim' if 'pneubot_sim' in names else (
                'hardware' if 'pneubot_driver' in names else 'unknown')
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self._skipped:
                continue
            if not self._wanted(topic):
                self._skipped[topic] = 'excluded'
                continue
            if len(types) != 1:
                self._skip(topic, f'it carries {len(types)} types ({", ".join(types)})', 'warning')
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue  # subscribers only, so far: look again on the next poll
            self._subscribe(topic, types[0], pubs)
        all_matched = bool(self._subs) and not self.unmatched()
        if all_matched and not self._all_matched:
            self.get_logger().info(f'recording in full: {self.matched_summary()}')
        self._all_matched = all_matched

    def _subscribe(self, topic, msgtype, pubs):
        cls = message_class(msgtype)
        if cls is None:
            self._skip(topic, f'its type {msgtype} is not installed', 'warning')
            return
        offers = [offered_qos(info.qos_profile) for info in pubs]
        try:
            rihs01 = self._writer.add_topic(topic, msgtype, offers)
        except BagWriterError as err:
            self._skip(topic, str(err), 'warning')
            return
        graph_hash = str(pubs[0].topic_type_hash)
        if graph_hash.startswith('RIHS01_') and graph_hash != rihs01:
            self.get_logger().warning(f'{topic}: the publisher\'s type hash {graph_hash} differs from the '
                                      f'recorded definition\'s {rihs01} ({msgtype} versions differ)')
        qos = match_offered_qos(offers, depth=self._p['queue_depth'])
        # Publishers that keep only their newest sample (latched state, KEEP_LAST 1) replace one that
        # the recorder has not acknowledged yet by design: counted as superseded, not as lost.
        newest_only = all(o.history == 'keep_last' and o.depth == 1 for o in offers)
        events = SubscriptionEventCallbacks(message_lost=functools.partial(self._on_lost, topic, newest_only))
        self._subs[topic] = create_draining_subscription(
            self, cls, topic, functools.partial(self._on_message, topic), subscription_profile(qos), raw=True,
            event_callbacks=events)
        self.get_logger().debug(f'recording {topic} ({msgtype}, {qos.reliability}, {qos.durability})')

    def unmatched(self):
        """Topics recorded whose publishers the subscription has not all matched yet: {topic: (matched, known)}.

        Discovery tells this node of a publisher before the two endpoints match; until they do,
        that publisher's messages do not reach the bag. A session is recorded in full from the
        moment this is empty.
        """
        out = {}
        for topic, sub in self._subs.items():
            matched, known = sub.get_publisher_count(), self.count_publishers(topic)
            if matched < known:
                out[topic] = (matched, known)
        return out

    def matched_summary(self):
        """One line: every publisher matched, or which are still waiting."""
        waiting = self.unmatched()
        if not waiting:
            return f'every publisher matched on {len(self._subs)} topics'
        names = ', '.join(f'{t} ({m} of {k})' for t, (m, k) in sorted(waiting.items()))
        return f'waiting to match publishers on {len(waiting)} of {len(self._subs)} topics: {names}'

    def _on_lost(self, topic, newest_only, status):
        # Into session.yaml (SessionMeta.add_counts): lost_in_transport counts in its lost.
        n = int(status.total_count_change)
        (self._superseded if newest_only else self._transport_lost)[topic] += n
        if not newest_only:
            self.get_logger().warning(f'{topic}: {n} message(s) lost in transport ({self._transport_lost[topic]} '
                                      'this recording)')

    def _on_message(self, topic, data):
        writer = self._writer
        if writer is not None:
            writer.write(topic, data, self.get_clock().now().nanoseconds)

    # ------------------------------------------------------------------ services
    def _on_start(self, request, response):
        if self._writer is not None:
            # Also the way to ask whether recording is complete yet: the line says which
            # publishers are still to match.
            response.success = False
            response.message = f'already recording to {self._out_dir}; {self.matched_summary()}'
            return response
        try:
            self.start_recording()
        except (BagWriterError, SessionMetaError, OSError) as err:
            response.success, response.message = False, f'cannot start: {err}'
            return response
        response.success, response.message = True, f'recording to {self._out_dir}'
        return response

    def _on_stop(self, request, response):
        # Closing drains the writer's queue: bounded by the backlog, normally a few ms.
        report = self.stop_recording()
        if report is None:
            response.success, response.message = False, 'not recording'
            return response
        response.success = report.error is None
        response.message = f'stopped recording to {self._out_dir}: {report.summary()}'
        return response


def main(args=None):
    # SIGINT and SIGTERM end the spin; on_stop then closes the current split cleanly.
    return run_node(RecorderNode, args, name='pneubot_recorder',
                    config_errors=(BagWriterError, SessionMetaError, ParameterException, ForceModelError),
                    on_stop=lambda node: node.close())

if __name__ == '__main__':
    sys.exit(main(sys.argv))
