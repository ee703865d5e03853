"""Fault notifications: webhooks, their outbox and deliverer, and vehicles' silences."""
