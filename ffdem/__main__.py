"""``python -m ffdem``: the ``ffdem`` command line (:mod:`ffdem.cli`)."""

from .cli import main

raise SystemExit(main())
