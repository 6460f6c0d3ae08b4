"""``python -m formation_mj`` is the ``formation-mj`` command."""

from formation_mj.cli import main

raise SystemExit(main())
