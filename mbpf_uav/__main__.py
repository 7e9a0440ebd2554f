"""``python -m mbpf_uav``: the same as the ``mbpf-uav`` command."""

import os
import sys

try:
    from mbpf_uav.cli import run
except KeyboardInterrupt:  # Ctrl-C while Python was still loading the command itself
    print("mbpf-uav: interrupted", file=sys.stderr, flush=True)
    os._exit(130)

run()
