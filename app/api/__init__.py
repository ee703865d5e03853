"""HTTP layer: dependencies, body reading, the one error mapping, the routers."""
