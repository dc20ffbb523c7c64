"""`python -m clipwise_client ...`: the command-line interface."""

from clipwise_client.cli import main

raise SystemExit(main())
