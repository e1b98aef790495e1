"""Baselines the paper compares TSympOCNet with: the PINN and direct multiple shooting (IPOPT).

:mod:`planners.baselines.pinn` trains with TSympOCNet's own trainer and loss;
:mod:`planners.baselines.collocation` needs the optional extra ``ipopt`` and is imported
on use.
"""

__all__: list[str] = []
