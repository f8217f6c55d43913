"""The shipped configs: vehicle presets, link profiles, example process configs, the secure profile.

Installed as the data-only package ``mhg_configs`` (pyproject maps it to this directory), so a
wheel carries them and every process finds them with ``importlib.resources.files("mhg_configs")``.
"""
