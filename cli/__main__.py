"""``python -m cli ...``: the ``cpf`` command (what the launcher starts its children with)."""

import sys

from cli.app import main

sys.exit(main())
