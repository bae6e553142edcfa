"""The package's docstrings run as doctests."""

import doctest

import sot_bt


def test_docstring_examples_run():
    failures, tried = doctest.testmod(sot_bt, verbose=False)
    assert tried > 5
    assert failures == 0


def test_bt_docstring_examples_run():
    from sot_bt import bt

    failures, tried = doctest.testmod(bt, verbose=False)
    assert tried > 5
    assert failures == 0
