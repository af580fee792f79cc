"""`python -m dexemg_cli` is the `dexemg` command."""

from dexemg_cli.launcher import main

main()
