"""Simulated datasets, generated with the simulator (``workcell dataset generate``, ``workcell bench dataset``).

- ``kinds``: the dataset kinds by name (tabletop, pairs, pushing, video3d, clutter): a documented config and a
  function seed -> arrays of one file;
- ``clutter``: the cluttered workcell scenes (procedural objects, random looks, the Panda in view);
- ``generate``: the resumable driver (worker processes, each owning one Workcell; atomic files; meta.json);
- ``cli_generate`` and ``bench``: the commands.

The on-disk format and the torch-free loaders are in the shared library (``workcell.datasets``), so that
training and evaluation read the datasets without the simulator.
"""
