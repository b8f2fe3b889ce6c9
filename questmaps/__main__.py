"""``python -m questmaps ...``: the ``questmaps`` command (what ``torchrun -m questmaps`` starts)."""

from questmaps.cli import main

if __name__ == "__main__":
    main()
