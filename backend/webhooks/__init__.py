"""Webhooks: push events to maintenance systems, signed per the Standard Webhooks specification.

`events` writes what happened into the outbox (``webhook_deliveries``) in the transaction of the
change (the events themselves are made by `backend.services.notify`); `worker` sends the
outbox off the request path, in order per actuator, with retries; `process` runs it in a process
of its own beside the server's, and `runner` starts it there or as a task of the server's loop;
`urls` keeps webhook URLs off loopback, link-local and private networks.
"""

from backend.webhooks.events import EVENT_TYPES, emit

__all__ = ["EVENT_TYPES", "emit"]
