"""The paper's figures as transcribed (a copy of the project brief's shared/reference/rov_scanner_parameters.yaml,
bundled so the suite runs from a clone alone)."""
from pathlib import Path

import yaml

REFERENCE = Path(__file__).resolve().parent / "data" / "rov_scanner_parameters.yaml"


def load_reference() -> dict:
    return yaml.safe_load(REFERENCE.read_text())
