"""Frozen copies of the estimators as they were before they were restructured for speed.

They are the oracle of ``test_reference.py``: the product's faster SRIV and refinement must give
the same numbers to float precision. Test helpers only, never imported by the product.
"""
