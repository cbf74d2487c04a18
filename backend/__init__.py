"""The backend: the REST API v1 and the dashboard over the fleet's database (FastAPI).

``app.create_app`` is the composition root; ``api/`` holds the routes and their typed
dependencies; the services (ingest, analysis, health, alarms, trend, test requests) hold the work
behind them. Request and answer bodies are `contract.api`'s.
"""
