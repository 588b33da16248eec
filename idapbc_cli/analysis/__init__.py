"""The analysis layer: condition (8), cases A1/A2/A3, the LMI, the float core, the one verdict rule, the
exactness correction, the model checks, the linearized closed loop and its figures, ``check`` and
the nonlinear simulation.  Results are data; nothing here renders or imports :mod:`idapbc_cli.output`.
"""
