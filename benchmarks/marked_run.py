"""`demfat run ...` with a line on stderr when CHOLMOD's factorisation starts ("marker:
factorising") and one when it ends ("marker: factorised"): the moment for a Ctrl-C sent
during the factorisation (tests/test_reliability.py, benchmarks/ctrl_c.py).

    python benchmarks/marked_run.py run CASE.toml -o OUT.h5 -q
"""

import sys

from demfat.cli import main
from demfat.solvers import factor

plain = factor._cholmod_factor


def marked(*args):
    print("marker: factorising", file=sys.stderr, flush=True)
    got = plain(*args)
    print("marker: factorised", file=sys.stderr, flush=True)
    return got


factor._cholmod_factor = marked
main()
