"""``python -m fieldgrid`` runs the CLI."""

from fieldgrid.cli import main

raise SystemExit(main())
