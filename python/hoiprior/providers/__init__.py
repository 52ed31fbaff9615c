"""Example providers for the ``lift`` stage (``python:module:function`` in its config).

A provider is a plain function; the stage calls it in a worker process with NumPy arrays as
keyword arguments (docs/guide/lift.md, "Plugging in a model"). :mod:`hoiprior.providers.examples`
has working examples that need nothing beyond NumPy.
"""
