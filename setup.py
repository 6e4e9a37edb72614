"""Packages of the wheel: every package below each layer's folder, found, never listed by hand.

The folders protocol/, agents/ and scenarios/ install as etswarm.protocol, etswarm.agents and
etswarm.scenarios; etswarm/ is the top-level name (the small public API). Metadata is in
pyproject.toml.
"""

from setuptools import find_packages, setup

#: installed name -> folder of the checkout
LAYERS = {"etswarm": "etswarm", "etswarm.protocol": "protocol", "etswarm.agents": "agents",
          "etswarm.scenarios": "scenarios"}

packages = [f"{name}.{sub}" if sub else name
            for name, folder in LAYERS.items() for sub in ["", *find_packages(folder)]]
setup(packages=packages, package_dir=LAYERS)
