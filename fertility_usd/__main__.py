import sys

from fertility_usd.cli import main

sys.exit(main())
