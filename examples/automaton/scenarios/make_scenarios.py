"""Writes the CommonRoad scenarios of examples/automaton/scenarios/ with the commonroad-io
package (an independent writer of the 2020a XML format):

    python3 -m venv venv && venv/bin/pip install 'commonroad-io==2023.4'
    venv/bin/python examples/automaton/scenarios/make_scenarios.py

takeover.xml   a straight two-lane road (lanelets 1 and 2, 3.5 m wide, x from -20 to 300),
               a car at 8 m/s in the right lane from x = 30, the ego car at 12 m/s at the
               origin, the goal 140 m to 260 m on in the right lane (thesis Fig. 3.1).
shapes.xml     one lanelet, static obstacles of each shape (rectangle, circle, polygon) and a
               dynamic one turning, for the reader's tests.
"""
import os

import numpy as np
from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
from commonroad.common.util import AngleInterval, Interval, FileFormat
from commonroad.geometry.shape import Circle, Polygon, Rectangle
from commonroad.planning.goal import GoalRegion
from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
from commonroad.prediction.prediction import TrajectoryPrediction
from commonroad.scenario.lanelet import Lanelet
from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType, StaticObstacle
from commonroad.scenario.scenario import Scenario, ScenarioID
from commonroad.scenario.state import CustomState, InitialState
from commonroad.scenario.trajectory import Trajectory

HERE = os.path.dirname(os.path.abspath(__file__))
DT = 0.1


def lanelet(lid, y0, y1, x0=-20.0, x1=300.0, n=5):
    xs = np.linspace(x0, x1, n)
    left = np.array([[x, y1] for x in xs])
    right = np.array([[x, y0] for x in xs])
    center = (left + right) / 2
    return Lanelet(left, center, right, lid)


def write(scenario, problems, name):
    writer = CommonRoadFileWriter(scenario, problems, author="reachsynth", affiliation="reachsynth",
                                  source="make_scenarios.py", tags=set(), decimal_precision=6,
                                  file_format=FileFormat.XML)
    writer.write_to_file(os.path.join(HERE, name), OverwriteExistingFile.ALWAYS)


def ego(x, y, v, psi):
    return InitialState(position=np.array([x, y]), velocity=v, orientation=psi, yaw_rate=0.0,
                        slip_angle=0.0, time_step=0)


def takeover():
    s = Scenario(DT, ScenarioID(country_id="ZAM", map_name="Takeover", map_id=1))
    s.lanelet_network.add_lanelet(lanelet(1, -1.75, 1.75))
    s.lanelet_network.add_lanelet(lanelet(2, 1.75, 5.25))
    shape = Rectangle(4.5, 1.8)
    states = [CustomState(position=np.array([30.0 + 8.0 * DT * k, 0.0]), orientation=0.0,
                          velocity=8.0, time_step=k) for k in range(1, 201)]
    init = InitialState(position=np.array([30.0, 0.0]), orientation=0.0, velocity=8.0,
                        yaw_rate=0.0, slip_angle=0.0, time_step=0)
    traj = Trajectory(1, states)
    s.add_objects(DynamicObstacle(100, ObstacleType.CAR, shape, init,
                                  TrajectoryPrediction(traj, shape)))
    goal = GoalRegion([CustomState(position=Rectangle(120.0, 2.0, center=np.array([200.0, 0.0])),
                                   orientation=AngleInterval(-0.1, 0.1),
                                   time_step=Interval(0, 300))])
    problems = PlanningProblemSet([PlanningProblem(1000, ego(0.0, 0.0, 12.0, 0.0), goal)])
    write(s, problems, "takeover.xml")


def shapes():
    s = Scenario(DT, ScenarioID(country_id="ZAM", map_name="Shapes", map_id=2))
    s.lanelet_network.add_lanelet(lanelet(1, -2.0, 2.0, 0.0, 100.0, 3))
    s.add_objects(StaticObstacle(201, ObstacleType.PARKED_VEHICLE, Rectangle(4.0, 2.0),
                                 InitialState(position=np.array([20.0, 1.0]), orientation=0.5,
                                              velocity=0.0, yaw_rate=0.0, slip_angle=0.0,
                                              time_step=0)))
    s.add_objects(StaticObstacle(202, ObstacleType.CONSTRUCTION_ZONE, Circle(1.5),
                                 InitialState(position=np.array([40.0, -1.0]), orientation=0.0,
                                              velocity=0.0, yaw_rate=0.0, slip_angle=0.0,
                                              time_step=0)))
    s.add_objects(StaticObstacle(203, ObstacleType.ROAD_BOUNDARY,
                                 Polygon(np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 1.5]])),
                                 InitialState(position=np.array([60.0, 0.5]), orientation=0.0,
                                              velocity=0.0, yaw_rate=0.0, slip_angle=0.0,
                                              time_step=0)))
    shape = Rectangle(4.5, 1.8)
    states = [CustomState(position=np.array([10.0 + 1.0 * k, 0.1 * k]), orientation=0.05 * k,
                          velocity=10.0, time_step=k) for k in range(1, 11)]
    init = InitialState(position=np.array([10.0, 0.0]), orientation=0.0, velocity=10.0,
                        yaw_rate=0.0, slip_angle=0.0, time_step=0)
    s.add_objects(DynamicObstacle(204, ObstacleType.CAR, shape, init,
                                  TrajectoryPrediction(Trajectory(1, states), shape)))
    goal = GoalRegion([CustomState(position=Rectangle(10.0, 4.0, center=np.array([90.0, 0.0]),
                                                      orientation=0.3),
                                   velocity=Interval(5.0, 15.0),
                                   time_step=Interval(10, 80))])
    problems = PlanningProblemSet([PlanningProblem(2000, ego(0.0, 0.0, 10.0, 0.0), goal)])
    write(s, problems, "shapes.xml")


if __name__ == "__main__":
    takeover()
    shapes()
