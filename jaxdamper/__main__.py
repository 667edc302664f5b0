import sys

from jaxdamper.cli import main

sys.exit(main())
