"""The control laws there are: every entry point of the group ``vsc_ros.controllers``.

``NAME = "module:Class"`` in a distribution's entry points registers a law (``setup.py`` of this package
registers the shipped ones the same way); the name is what a scenario's ``controller`` parameter says. Every
place that needs the controller kinds (the schema's choices and groups, the factories, the nodes'
parameters, the manager, analysis, ``bench``, ``design``) asks this module, so a law installed by another
package runs everywhere without an edit here (``docs/adding-a-controller.md``).

A plugin that fails to load is reported once on stderr (its name, target and the error) and left out; two
distributions registering one name differently, or two laws declaring one parameter differently, is an error.
"""
from __future__ import annotations

import functools
import sys
from importlib import metadata

from vsc_ros.core.parameters import ParameterSpec

GROUP = "vsc_ros.controllers"
#: parameter groups of the scenario itself, which no law may declare parameters in
RESERVED_GROUPS = ("plant", "reference", "montecarlo", "puma560", "urdf", "trajectory")


class RegistryError(ValueError):
    """The registered laws contradict one another (one line)."""


@functools.cache
def _entry_points() -> dict[str, str]:
    """name -> "module:Class" of every registered law (identical duplicates, e.g. an editable and a colcon
    install of one package on the path, counted once)."""
    found: dict[str, str] = {}
    for entry in metadata.entry_points(group=GROUP):
        if entry.name in found and found[entry.name] != entry.value:
            raise RegistryError(f"controller {entry.name!r} is registered twice, as {found[entry.name]} and "
                                f"{entry.value}: uninstall one of the packages")
        found[entry.name] = entry.value
    if not found:
        raise RegistryError(f"no control law is registered (entry-point group {GROUP!r} is empty): install "
                            "vsc_ros (pip install -e . or colcon build) so that its laws are registered")
    return dict(sorted(found.items()))


@functools.cache
def laws() -> dict[str, type]:
    """name -> law class of every law that loads, in name order."""
    loaded = {}
    for name, target in _entry_points().items():
        module_name, _, attribute = target.partition(":")
        try:
            module = __import__(module_name, fromlist=["_"])
            law = module
            for part in attribute.split("."):
                law = getattr(law, part)
            _check_law(name, law)
        except Exception as error:   # a broken plugin must not take the shipped laws down with it
            print(f"vsc_ros: controller plugin {name!r} ({target}) not loaded: {type(error).__name__}: {error}",
                  file=sys.stderr)
            continue
        loaded[name] = law
    return loaded


def _check_law(name: str, law) -> None:
    for attribute in ("from_parameters", "update", "state", "restore", "PARAMETERS"):
        if not hasattr(law, attribute):
            raise TypeError(f"{law!r} has no {attribute} (see vsc_ros.core.control.law.ControlLaw)")
    for spec in law.PARAMETERS:
        if not isinstance(spec, ParameterSpec):
            raise TypeError(f"PARAMETERS holds {spec!r}, not a ParameterSpec")
        group = spec.name.split(".", 1)[0]
        if "." not in spec.name or group in RESERVED_GROUPS:
            raise TypeError(f"parameter {spec.name!r} must be named <group>.<name>, the group the law's own "
                            f"(not one of {', '.join(RESERVED_GROUPS)})")


def names() -> tuple[str, ...]:
    """The registered controller kinds (a scenario's ``controller`` values)."""
    return tuple(laws())


def law(name: str) -> type:
    """The law class registered as ``name``; KeyError naming the registered ones."""
    try:
        return laws()[name]
    except KeyError:
        raise KeyError(f"unknown controller {name!r} (registered: {', '.join(names())})") from None


@functools.cache
def parameters() -> dict[str, ParameterSpec]:
    """Every law's parameter specs by name (a spec two laws share once)."""
    specs: dict[str, ParameterSpec] = {}
    owner: dict[str, str] = {}
    for name, law_class in laws().items():
        for spec in law_class.PARAMETERS:
            if spec.name in specs and specs[spec.name] != spec:
                raise RegistryError(f"controllers {owner[spec.name]!r} and {name!r} declare the parameter "
                                    f"{spec.name!r} differently: share one spec or use a group of your own")
            specs.setdefault(spec.name, spec)
            owner.setdefault(spec.name, name)
    return specs


@functools.cache
def readers(parameter: str) -> tuple[str, ...]:
    """The controller kinds whose law reads ``parameter`` (empty: no law's)."""
    return tuple(name for name, law_class in laws().items() if any(s.name == parameter for s in law_class.PARAMETERS))


def groups(kinds=None) -> tuple[str, ...]:
    """The parameter groups the laws ``kinds`` (default: every law) read, in name order."""
    chosen = names() if kinds is None else kinds
    return tuple(dict.fromkeys(group for kind in chosen for group in law(kind).groups()))
