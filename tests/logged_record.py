"""``record(run, path)`` as the notebooks call it, but written through the public logging API
(``simulate.open_recording``, docs/logging.md): the run is computed in memory and its samples
are appended to a recording opened for the built-in model, as a user's own loop would append
its own. The residual and extra channels are then the logging API's, computed from the
model description's formulas. tests/test_notebooks.py executes the notebooks with it."""

from simulate import Simulator, open_recording, simulate
from simulate.models import get_model


def record(run, path):
    trajectory = simulate(run)
    description = get_model(run.model).description
    columns = {name: i for i, name in enumerate(trajectory.fields)}

    def block(role):
        names = [item if isinstance(item, str) else item["name"] for item in description.get(role, ())]
        return trajectory.rows[:, [columns[name] for name in names]] if names else None

    options = {name: value for name, value in run.formulation_options.items()}
    simulator = Simulator(name=run.formulation, integrator=run.method or "", settings=options)
    with open_recording(path, run.model, simulator=simulator, parameters=run.parameters) as recording:
        recording.append_block(trajectory.rows[:, columns["t"]], block("coordinates"), block("velocities"),
                               reactions=block("reactions"), measured=block("measured"))
        recording.stats.update(trajectory.stats)
        if trajectory.status != "ok":
            recording.fail(trajectory.reason)
    return trajectory
