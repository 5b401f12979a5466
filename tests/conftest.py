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
