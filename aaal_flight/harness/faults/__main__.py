"""``python -m aaal_flight.harness.faults child ARGS_JSON``: the follower app of one row."""

import os
import sys

from aaal_flight.harness.faults.child import child_main

if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "child":
        os.environ.setdefault("PYTHONUNBUFFERED", "1")
        raise SystemExit(child_main(sys.argv[2:]))
    raise SystemExit("usage: python -m aaal_flight.harness.faults child ARGS_JSON "
                     "(use aaal faults)")
