"""The arm team on a ROS 2 install: recorder, reference, id_node and (simulated) the plant, for any robot.

    ros2 launch coop_dynamics coop_team.launch.py [config:=/path/system.yaml] [params_file:=my.yaml]
        [use_sim_time:=auto|true|false] [robot_description:=robot.urdf] [namespace:=/team1]
        [plant:=true|false] [record:=false] [output:=recordings/run_x] [duration:=2.0]
        [distribution:=optimal]

The same plan as ``coop_team`` (coop_dynamics/nodes/team_plan.py, one plan for both): every node
gets the config; parameters come from the shipped config/<node>.yaml (``/**:`` keys, nothing
per-system: joint_weights and payload follow the config), the team's wiring, ``params_file``
(every node; ``/**/id_node:`` keys one), then the arguments given. The plant runs in lockstep
and publishes state 0 only once id_node and the recorder listen; every other node is on its
/clock (``use_sim_time:=auto``). On a real robot: ``plant:=false`` (no /clock: wall time), the
drivers' topics named in ``params_file`` (``joint_states_topic``, ``effort_controllers``) or by
remapping. ``robot_description:=FILE`` starts robot_state_publisher with it, in the namespace,
for a config whose arms say ``urdf: {source: robot_description}``. A bad argument stops the
launch with one line naming it.
"""

from launch.actions import DeclareLaunchArgument, LogInfo, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription


def _team(context):
    from coop_dynamics.nodes.team_plan import ARGUMENTS, team_plan

    plan = team_plan(
        {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS},
        FindPackageShare("coop_dynamics").perform(context),
    )
    actions = [LogInfo(msg=f"coop_team: {note}") for note in plan.notes]
    namespace = plan.nodes[0].namespace or None
    if plan.robot_description is not None:  # latched on robot_description in the namespace, first
        actions.append(
            Node(
                package="robot_state_publisher",
                executable="robot_state_publisher",
                namespace=namespace,
                output="screen",
                parameters=[{"robot_description": plan.robot_description, "use_sim_time": plan.use_sim_time}],
            )
        )
    for spec in plan.nodes:
        actions.append(
            Node(
                package=spec.package,
                executable=spec.executable,
                namespace=spec.namespace or None,
                output="screen",
                parameters=list(spec.parameters),
            )
        )
    return actions


def generate_launch_description() -> LaunchDescription:
    from coop_dynamics.nodes.team_plan import ARGUMENTS

    return LaunchDescription(
        [
            *(
                DeclareLaunchArgument(name, default_value=default, description=text)
                for name, (default, text) in ARGUMENTS.items()
            ),
            OpaqueFunction(function=_team),
        ]
    )
