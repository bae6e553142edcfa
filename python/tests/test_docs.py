"""The package's docstrings run as doctests."""

import doctest

import sot_bt


def test_docstring_examples_run():
    failures, tried = doctest.testmod(sot_bt, verbose=False)
    assert tried > 5
    assert failures == 0
