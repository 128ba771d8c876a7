"""``python -m shear_cell``: the shear-cell command-line tool."""
from shear_cell.cli.main import main

raise SystemExit(main())
