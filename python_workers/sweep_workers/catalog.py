"""The environments, methods and stages these workers implement.

The list is `catalog.json` beside this file; sweep validates experiment
files against the same file, so the two sides cannot disagree.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Any


@lru_cache(maxsize=1)
def catalog() -> dict[str, Any]:
    return json.loads((Path(__file__).parent / "catalog.json").read_text())


def env_spec(name: str) -> dict[str, Any]:
    return catalog()["envs"][name]


def method_names() -> list[str]:
    return [m["name"] for m in catalog()["methods"]]


def method_stages(name: str) -> list[str]:
    return next(m["stages"] for m in catalog()["methods"] if m["name"] == name)
