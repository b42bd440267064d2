"""``graspd sim``: the simulated rig as a process of its own (``service``), its ports file
(``ports``) and its command line (``cli``). It serves the daemon's own ``sim.*`` endpoints
(``server.api.endpoints_sim``), so it sits above the API in the layers."""
