"""Packaging detail pyproject.toml cannot say: ``conf/`` (the configs' source, at the top level of the
repository) ships inside the wheel as ``depthbins/conf`` (package data of ``depthbins.conf``), so an
installed ``depthbins-train`` finds its configs without the repository; and depthbins' launchers
ship in Hydra's plugin namespace (``hydra_plugins.depthbins_launcher``, a namespace package, where
Hydra looks for launchers). Everything else is in pyproject.toml."""

from setuptools import find_packages, setup

setup(
    packages=find_packages("src") + ["hydra_plugins.depthbins_launcher", "depthbins.conf"],
    package_dir={"": "src", "depthbins.conf": "conf"},
    package_data={"depthbins": ["py.typed"], "depthbins.conf": ["*.yaml", "**/*.yaml"]},
)
