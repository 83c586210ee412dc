"""pneubot_common: what every node package of pneubot shares (docs/design.md, "Package layout").

ROS-free: ``safety`` and ``safety_config`` (the supervisor before the valves and its settings),
``estimate`` (the velocity estimate), ``round_trip`` (sample-to-command timing), ``realtime``
(SCHED_FIFO and locked memory), ``checks`` (the range checks every package's settings use),
``joint_input`` (joint angles by name within the limits' margin), ``errors``. The one rclpy-side
module is ``node_support``.
"""
