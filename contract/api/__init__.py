"""The REST API's bodies (requests and answers), pydantic only.

`schemas` holds the resources (actuators, tests, baselines, alarms, the fleet); the routes of
`backend.api` declare these as their ``response_model`` and the dashboard's typed client is
generated from the OpenAPI document they make.
"""
