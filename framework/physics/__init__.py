"""The physics analysis of frictional-families, apart from the machinery.

Everything here is a pure function of stored arrays, with no knowledge of
configs, the store, the registry, executors or the command line:

* :mod:`framework.physics.packing`: the ``Packing`` and ``ContactNetwork``
  types, periodic geometry, packing fraction, contacts, rattlers, the saddle
  order m and q2;
* :mod:`framework.physics.balance`: the force- and torque-balance system of a
  contact network and the checks of a mu_min certificate;
* :mod:`framework.physics.volumes`: the volume measures V_m(mu) of spring-network
  branches (lines for m = 1, sheets for m = 2);
* :mod:`framework.physics.histograms`: P_m(mu) and <z(mu)> from stored packings.

The machinery (``config``, ``store``, ``plugins``, ``experiments``,
``execution``, ``cli``) and the figures (``plotting*``) live one level up, in
:mod:`framework`; plugins import physics from here, never the reverse.
"""
