"""Write each catalog robot as a robot file: ``python -m robocal.kinematics.export_catalog [OUT_DIR]``.

Default ``OUT_DIR`` is the shipped folder ``robocal/kinematics/robots``; run
it after changing :mod:`robocal.kinematics.catalog` (a test fails while the
shipped files are stale).
"""

from __future__ import annotations

import argparse

from .robotfile import export_catalog


def main(argv=None) -> int:
    """Command-line entry; prints the files written."""
    ap = argparse.ArgumentParser(prog="python -m robocal.kinematics.export_catalog", description=__doc__.splitlines()[0])
    ap.add_argument("out_dir", nargs="?", default=None, help="folder to write into (default: the shipped files)")
    args = ap.parse_args(argv)
    for p in export_catalog(args.out_dir):
        print(p)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
