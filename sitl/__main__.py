"""`python -m sitl ...`, the same as the `sitl` command."""

from sitl.cli import main

raise SystemExit(main())
