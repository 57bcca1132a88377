"""``dob certify``: the certificate of a residual policy (Lipschitz bounds, disk margins).

- :mod:`~train.certify.run`: the certificate;
- :mod:`~train.certify.report`: its files and tables.
"""

__all__: list[str] = []
