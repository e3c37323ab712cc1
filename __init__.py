"""formation: distributed multi-robot formation switching (Kanjanawanishkul, Hofmeister & Zell).

The repository's top-level folders are this package's subpackages:

    formation.agents      the robots: asyncio actors, their decisions and controllers
    formation.transport   the bus: in-memory (virtual time) and Eclipse Zenoh, messages, auth
    formation.world       the physics process: unicycles, sensing, radio range, the trace
    formation.scenarios   scenario files: schema, loading, the shipped scenarios, paths
    formation.tools       the ``formation`` command: cli, launchers, viewers, studies
"""

__version__ = "0.1.0"
