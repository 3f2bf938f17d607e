"""``python tests/ddp_report_group.py eval ...``: ``tode`` (``tode.cli.main``), then one
line, :data:`GROUP_LINE`, saying whether this process still has a ``torch.distributed``
process group initialised once ``main`` has returned; exits with main's code.

Run under torchrun by test_engine_ddp.py: every process of ``tode eval`` must end the
group it joined, on success and on failure.
"""

from __future__ import annotations

import os
import sys

import torch.distributed as dist

from tode.cli import main

#: the line each process prints after main returns
GROUP_LINE = "rank {rank}: process group initialised at exit: {initialised}"


if __name__ == "__main__":
    code = main()
    print(GROUP_LINE.format(rank=os.environ.get("RANK", "0"),
                            initialised=dist.is_initialized()), flush=True)
    sys.exit(code)
