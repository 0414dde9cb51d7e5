"""``python -m orchard_sim`` runs the command line."""

from orchard_sim.cli import main

main()
