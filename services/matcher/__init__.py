"""The style matcher (Puppet Master / Puppet Dancer, seeds 000 and 001): pure logic, no Zenoh.

- ``features``   per-tick feature vectors (planar, joints) and their normalisation
- ``search``     the incremental windowed search over all training frames (and the naive reference)
- ``selection``  sticky patches, blacklist, reinforcement weights
- ``algorithms`` the algorithms by name (dancer, master, random-patches, third-party entry points)
- ``datasets``   the crash-safe dataset store (docs/DATASETS.md)
- ``engine``     the per-tick core the service drives
- ``bench``      ``sbd bench matcher``
"""
