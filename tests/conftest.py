"""Test-suite configuration: the fixture modules, registered once for every test module.

Registering them as plugins (rather than importing fixtures by name into each test module)
makes pytest build a session-scoped fixture once per session, not once per importing module.
Plain helpers and constants of these modules are still imported normally.
"""

pytest_plugins = [
    "tests.dexycb_fixtures",
    "tests.mano_fixtures",
    "tests.obman_fixtures",
    "tests.build_fixtures",
]


def pytest_collection_modifyitems(config, items):
    """Tests marked ``runs_first`` (the minutes-long over-fitting check) go first: pytest-xdist
    hands tests out in collection order, so a long test collected last would run alone at
    the end of the suite on one core while the other waits."""
    items.sort(key=lambda item: item.get_closest_marker("runs_first") is None)
