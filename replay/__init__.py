"""Reading hopper-rt logs back and re-running the controllers on them.

Empty until the replay issue lands; the package exists so the layout of ``DESIGN.md``
installs from the first release.
"""
