"""Credentials: device tokens bound to one vehicle, API keys with reader/admin roles."""
