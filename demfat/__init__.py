"""demfat: fatigue crack growth in bonded-particle (DEM) models of quasi-brittle materials.

The method is that of "A discrete element contact model for fatigue crack growth analysis"
(see README); equation numbers in the code refer to that paper.
"""

__version__ = "0.1.0"
