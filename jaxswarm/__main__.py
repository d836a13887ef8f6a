import sys

from jaxswarm.cli import main

sys.exit(main())
