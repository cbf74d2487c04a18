"""The gateway service: discovery, scheduling, capture, the spool and the upload to the backend.

- ``service``: the service's tick (discovery, tests, the backend's test requests);
- ``spool``: store and forward on disk; ``uploader``: the ordered, retried upload of the spool;
- ``loop_schedule``: when the closed-loop identification tests run, and their records' way up.
"""
