"""Run by tests/test_deploy.py in a process of its own: two OpenVINO runners each compile
the network (at two input shapes) and are freed in the order they were made (not the
reverse), then, with a Python SIGCHLD handler installed (as a DataLoader with workers
leaves one), child processes exit. Exit code 0 when the process survives; it died with SIGSEGV
when OpenVINO left the thread on an unmapped signal stack."""

import faulthandler
import gc
import signal
import subprocess
import sys

import numpy as np

from tode.deploy.runners import OpenVinoRunner
from tode.deploy.signal_stack import current_signal_stack

faulthandler.enable()  # gives the main thread an alternate signal stack, as pytest does
onnx_path, width, height = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
before = current_signal_stack()
runners = [OpenVinoRunner(onnx_path, threads=1) for _ in range(2)]
for runner in runners:
    for batch in (1, 2):
        runner(np.zeros((batch, 3, height, width), np.float32),
               np.ones((batch, 1, height, width), np.float32))
del runner
while runners:
    del runners[0]
    gc.collect()
after = current_signal_stack()
print("stack kept:", (before.ss_sp, before.ss_size) == (after.ss_sp, after.ss_size), flush=True)
signal.signal(signal.SIGCHLD, lambda signum, frame: None)
for _ in range(3):
    subprocess.run(["true"], check=True)
print("survived", flush=True)
