"""Sizes the models and their trainers' settings share, in a module without casadi or torch
(the training configs, ``rampnet.learning.train_configs``, read them for ``--help``)."""

#: RK4 steps of the nominal flow in the PINN's "nominal" ansatz: one, as the nominal MPC model
#: (``models.nominal.NominalModel``), so that N = 0 *is* the nominal model
NOMINAL_SUBSTEPS = 1
#: hidden width of the KNODE residual network (``KnodeTrainConfig.hidden``)
KNODE_WIDTH = 64
