"""Robot models used by the skillgeo experiments.

Submodules are imported explicitly (``from skillgeo.robots import planar_arm``);
nothing heavy (e.g. the Nao/MuJoCo subpackage) is imported here.
"""
