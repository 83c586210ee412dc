"""The bench's CPU reading (pneubot_bench.live_graph.process_cpu_seconds), on a real child process.

Experiment 6's ratio and its split between the spinning thread and the middleware's threads
are differences of these readings; a process that is gone reads None, never a stale number.
"""

import subprocess
import sys

from pneubot_bench.live_graph import process_cpu_seconds

# The main thread sleeps; a second thread burns 0.4 s of CPU, says "done" and stays alive.
_CHILD = r'''
import threading, time
def burn():
    t0 = time.thread_time()
    while time.thread_time() - t0 < 0.4:
        pass
    print('done', flush=True)
    time.sleep(60)
threading.Thread(target=burn, daemon=True).start()
time.sleep(60)
'''


def test_the_total_and_the_split_between_the_main_thread_and_the_others():
    child = subprocess.Popen([sys.executable, '-c', _CHILD], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == 'done'
        total = process_cpu_seconds(child.pid)
        main, others = process_cpu_seconds(child.pid, threads=True)
        # The kernel counts in clock ticks (10 ms here): two of them are allowed.
        assert total >= 0.38
        assert others >= 0.38                       # the burning thread is not the main one
        assert main < total - 0.38                  # the interpreter's start-up only
        assert abs(main + others - total) < 0.05    # the threads' times add up to the process's
    finally:
        child.kill()
        child.wait(timeout=10)
    assert process_cpu_seconds(child.pid) is None
    assert process_cpu_seconds(child.pid, threads=True) is None
