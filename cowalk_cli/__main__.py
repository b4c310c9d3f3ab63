"""``python -m cowalk_cli``: the same as the ``cowalk`` command."""

import sys

from cowalk_cli.main import main

sys.exit(main())
