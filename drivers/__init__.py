"""Device interfaces and their backends (the simulated rig, the serial I/O board).

Empty until the driver issue lands; the package exists so the layout of
``DESIGN.md`` installs from the first release.
"""
