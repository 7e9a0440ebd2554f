"""``python -m mbpf_uav``: the same as the ``mbpf-uav`` command."""

from mbpf_uav.cli import main

raise SystemExit(main())
