"""What a benchmark's own report says it was measured on (the line reproduce.sh also writes)."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def header() -> str:
    """``commit abc1234[ +uncommitted src], YYYY-MM-DD, N cores``."""
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip() or "unknown"
    dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "src"], cwd=ROOT).returncode
    return (f"commit {commit}{' +uncommitted src' if dirty else ''}, "
            f"{time.strftime('%Y-%m-%d', time.gmtime())}, {os.cpu_count()} cores")
