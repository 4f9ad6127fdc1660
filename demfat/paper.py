"""The paper's cases, defined once (Sec. 4.1): `demfat reproduce` writes them as case files.

The files in the repository's cases/ are these cases; a test keeps the two identical.
"""

import tomli_w

#: Sec. 4.1: b = 50 mm, h = 160 mm, w = 1 m, a0 = 12 mm, E = 10 GPa (k = 1e10 N/m),
#: M = 1.25, C = 1e-12 m (Pa m^0.5)^-M, sigma = 1 MPa; square packings of d = 1, 2, 4 mm.
PLATE_DIAMETERS_MM = (1, 2, 4)


def plate_case(diameter_mm: int) -> dict:
    """The Sec. 4.1 plate case for one particle diameter, as a TOML-ready dict."""
    return {
        "schema_version": 1,
        "case": {"name": f"plate_d{diameter_mm}",
                 "description": "Sec. 4.1 plate, 2b = 100 mm, h = 160 mm, a0 = 12 mm, square "
                                f"packing d = {diameter_mm} mm"},
        "specimen": {"kind": "plate", "width": 0.100, "height": 0.160, "thickness": 1.0,
                     "crack_length": 0.012, "crack_edges": "double"},
        "packing": {"kind": "square", "diameter": diameter_mm * 1e-3},
        "material": {"E": 10e9},
        "paris": {"C": 1e-12, "M": 1.25},
        "loading": {"sigma": 1e6},
        "fatigue": {"scheme": "paper", "step_control": "fixed", "dD_max": 1e-3, "D1": 1e-4,
                    "a_rel_max": 0.8},
        "solver": {"kind": "implicit"},
    }


def plate_case_text(diameter_mm: int) -> str:
    return tomli_w.dumps(plate_case(diameter_mm))
