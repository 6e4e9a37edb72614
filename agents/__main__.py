"""``python -m agents SCENARIO --id I ...``: one agent process (see :mod:`etswarm.agents.cli`).

Starts fast: ``protocol``'s names are imported lazily, so an agent that loads ``plan.npz``
imports numpy and Zenoh only (a TOML scenario still imports ``etswarm.protocol.spec.scenario``).
"""

import sys

from etswarm.agents.cli import main

sys.exit(main())
