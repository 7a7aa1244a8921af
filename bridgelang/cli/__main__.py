import sys

from bridgelang.cli import main

sys.exit(main())
