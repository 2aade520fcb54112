"""Where scenarios come from: the generated city families and their splits, and the
CityJSON importer with the shipped real cities (``data/cityjson``).
"""

from ._cityjson import CityJSONWarning, import_cityjson, shipped_city
from ._generator import FAMILIES, SCALE_LIMITS, SPLITS, TARGET_SCALE, generate_city, split_scenarios, split_specs

__all__ = [
    "CityJSONWarning",
    "import_cityjson",
    "shipped_city",
    "FAMILIES",
    "SCALE_LIMITS",
    "SPLITS",
    "TARGET_SCALE",
    "generate_city",
    "split_scenarios",
    "split_specs",
]
