"""``python -m tode ...``: the same commands as the ``tode`` script (:mod:`tode.cli`)."""

from tode.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
