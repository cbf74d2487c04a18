"""The CAN side of the gateway: the EMA protocol, the bus, test capture and raw CAN logs.

- ``protocol``: typed frames encoded and decoded with cantools from ``gateway/ema.dbc``;
- ``bus``: the python-can bus from settings;
- ``capture``: from a node's test-data stream to an ``ema.test/1`` record, with integrity checks;
- ``canlog``: raw CAN logs of tests, written by the gateway and read back offline;
- ``dbc_doc``: the protocol tables of ``docs/gateway.md``, generated from the DBC.
"""
