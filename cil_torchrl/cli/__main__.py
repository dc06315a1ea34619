"""``python -m cil_torchrl.cli``: the ``cil-torchrl`` command."""

from cil_torchrl.cli import main

raise SystemExit(main())
