"""etswarm.agents — one asyncio process per agent over Eclipse Zenoh (imports ``protocol`` only)."""
