"""Glue shared by the pneubot nodes: parameter descriptors, stamps, and ``main``.

The only ROS-side module of pneubot_description, kept here because every
node package depends on this one; it holds what the nodes of pneubot_sim,
pneubot_control and pneubot_admittance would otherwise each repeat.  The
rest of pneubot_description (the model, paths, errors) stays ROS-free: rclpy
and the message packages are imported inside the functions that need them,
so importing this module, or ``pneubot_description.model``, never needs them.

Example
-------
>>> stamp_to_ns(stamp_from_seconds(1.25))                 # doctest: +SKIP
1250000000
"""
import sys

__all__ = ['parameter_descriptor', 'stamp_from_seconds', 'stamp_from_ns', 'stamp_to_seconds',
           'stamp_to_ns', 'run_node']


def parameter_descriptor(text, lo=None, hi=None, read_only=False, integer=False):
    """A ParameterDescriptor with a description and, when ``lo`` is given, a range [lo, hi].

    ``integer`` makes it an IntegerRange (step 1), else a FloatingPointRange (any step);
    ``read_only`` for structure (loop rate, files, joint names: STYLE.md, "Parameters").
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    d = ParameterDescriptor(description=text, read_only=read_only)
    if lo is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return d


def stamp_from_ns(t_ns):
    """builtin_interfaces/Time of an integer time in ns."""
    from builtin_interfaces.msg import Time
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def stamp_from_seconds(t_s):
    """builtin_interfaces/Time of a time in s, rounded to the nearest ns."""
    return stamp_from_ns(int(round(t_s * 1e9)))


def stamp_to_ns(stamp):
    """Integer ns of a builtin_interfaces/Time (exact: stamps are compared as equal or not)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def stamp_to_seconds(stamp):
    """Seconds (float) of a builtin_interfaces/Time."""
    return stamp.sec + stamp.nanosec * 1e-9


def run_node(node_class, args=None, *, name, config_errors, log_fatal=False):
    """The nodes' ``main``: init, construct, spin until Ctrl-C or shutdown, destroy; the exit code.

    Parameters
    ----------
    node_class : callable
        Builds the node (no arguments).
    args : list of str, optional
        Command line for ``rclpy.init``.
    name : str
        The node's name, for the start-up error.
    config_errors : tuple of exception classes
        What the constructor raises for a bad configuration: reported in one line, exit code 2
        (anything else is a bug and keeps its traceback).
    log_fatal : bool
        False: the error is printed as ``<name>: <error>`` on stderr; True: logged at FATAL on
        the ``<name>`` logger as ``cannot start: <error>``.

    Returns
    -------
    int
        0 after a normal shutdown, 2 when the configuration was refused.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    rclpy.init(args=args)
    try:
        node = node_class()
    except tuple(config_errors) as exc:
        if log_fatal:
            rclpy.logging.get_logger(name).fatal(f'cannot start: {exc}')
        else:
            print(f'{name}: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
