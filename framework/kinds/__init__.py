"""Built-in experiment kinds, registered through the same hook a third-party
package would use (entry point ``kinds`` in the ``families.plugins`` group)."""
from framework.plugins import hookimpl


@hookimpl
def families_experiment_kinds():
    from framework.kinds.crossover import CrossoverKind
    from framework.kinds.jamming_ensemble import JammingEnsemble
    from framework.kinds.pipeline import Pipeline
    from framework.kinds.probability import ProbabilityFit, ZPrediction
    from framework.kinds.spring_network import SpringNetworkKind
    from framework.kinds.stability import Stability
    from framework.kinds.tradeoff import Tradeoff

    return [JammingEnsemble(), Stability(), ProbabilityFit(), ZPrediction(), Pipeline(), Tradeoff(), SpringNetworkKind(),
            CrossoverKind()]
