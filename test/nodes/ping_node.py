"""Two tiny nodes for the runner-script test: `ping` publishes a counter, `pong` echoes it back."""
import sys

from rclpy.node import Node
from std_msgs.msg import Int64


class Ping(Node):
    def __init__(self):
        super().__init__('test_ping')
        self.declare_parameter('period_s', 0.05)
        self.pub = self.create_publisher(Int64, 'ping', 10)
        self.count = 0
        self.timer = self.create_timer(self.get_parameter('period_s').value, self.tick)

    def tick(self):
        self.count += 1
        self.pub.publish(Int64(data=self.count))


class Pong(Node):
    def __init__(self):
        super().__init__('test_pong')
        self.pub = self.create_publisher(Int64, 'pong', 10)
        self.sub = self.create_subscription(Int64, 'ping', lambda m: self.pub.publish(m), 10)


def main(argv=None):
    argv = sys.argv if argv is None else argv
    role = argv[1] if len(argv) > 1 and not argv[1].startswith('-') else 'ping'
    from pneubot_common.node_support import run_node
    return run_node(Ping if role == 'ping' else Pong, args=argv, name=f'test_{role}', config_errors=())
