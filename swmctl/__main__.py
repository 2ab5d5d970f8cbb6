"""``python -m swmctl`` (also what ``accelerate launch -m swmctl ...`` runs)."""

from swmctl.cli import main

if __name__ == "__main__":
    main()
