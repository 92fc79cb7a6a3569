#pragma once
// Every LCM channel of the system, in one place (docs/messages.md). Code never spells a
// channel name as a string literal.

namespace vitreo::channels {

inline constexpr char kRobotState[] = "ROBOT_STATE";              // robot_sim -> supervisor+planner
inline constexpr char kRobotCommand[] = "ROBOT_COMMAND";          // supervisor -> robot_sim only
inline constexpr char kRobotStatus[] = "ROBOT_STATUS";            // robot_sim health, 10 Hz
inline constexpr char kOctScan[] = "OCT_SCAN";                    // robot_sim -> mapper, 700 Hz
inline constexpr char kSimTruth[] = "SIM_TRUTH";                  // robot_sim -> evaluation only
inline constexpr char kRetinaModel[] = "RETINA_MODEL";            // mapper -> planner, supervisor
inline constexpr char kMapperStatus[] = "MAPPER_STATUS";          // mapper -> supervisor
inline constexpr char kTrajectory[] = "TRAJECTORY";               // planner -> supervisor
inline constexpr char kCoverage[] = "COVERAGE";                   // planner -> evaluation, operator
inline constexpr char kPlannerStatus[] = "PLANNER_STATUS";        // planner -> operator, evaluation
inline constexpr char kSupervisorStatus[] = "SUPERVISOR_STATUS";  // supervisor -> all
inline constexpr char kOperator[] = "OPERATOR";                   // vitreo-ctl -> supervisor

}  // namespace vitreo::channels
