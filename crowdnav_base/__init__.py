"""The floor under every package of crowdnav-study: it imports nothing of the project.

- :mod:`crowdnav_base.errors`: the root error :class:`~crowdnav_base.errors.CrowdNavError`.
- :mod:`crowdnav_base.resources`: the data folders of a checkout or of an installed wheel.
- :mod:`crowdnav_base.processes`: ``crowdnav ...`` subcommands as supervised child processes.
- :mod:`crowdnav_base.signals`: SIGTERM handled like Ctrl-C.

The layering (``docs/CONTRIBUTING.md``, checked by ``lint-imports``): ``crowdnav`` (the CLI) ->
``studyapp`` (the app) -> ``analysis`` (the library) -> ``planners`` -> ``crowdnav_base``.
"""
