"""`python -m agent.cli`: the g1talk command line."""

from agent.cli.main import main

main()
