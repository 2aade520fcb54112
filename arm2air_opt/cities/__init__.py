"""Where scenarios come from: the generated city families and their splits, and the
CityJSON importer with the shipped real cities (``data/cityjson``), and grids of their
translated copies (``tile_cityjson``) for big real cities.

An importer only reads its format into buildings in metres; the site layer (``_site``)
does the rest for every format: crop, local frame, altitude corridor, endpoints, Provenance.
"""

from ._cityjson import CityJSONWarning, import_cityjson, shipped_city
from ._generator import FAMILIES, SCALE_LIMITS, SPLITS, TARGET_SCALE, generate_city, split_scenarios, split_specs
from ._tile import tile_cityjson

__all__ = [
    "CityJSONWarning",
    "import_cityjson",
    "shipped_city",
    "tile_cityjson",
    "FAMILIES",
    "SCALE_LIMITS",
    "SPLITS",
    "TARGET_SCALE",
    "generate_city",
    "split_scenarios",
    "split_specs",
]
