"""Built-in scene files shipped as package data (``importlib.resources``)."""
