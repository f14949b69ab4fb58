"""Real robots: logging sessions from a control loop, data-quality guards, robot backends, and the
importer of the published Franka CSV logs. Importing this package loads neither MuJoCo nor
panda-py (each loads when its backend is created)."""
from phypush_data.real.backends import (PandaPyRobot, PushMotion, PushTarget, RecordResult, RobotBackend,
                                        RobotState, SimRobot, SimRobotConfig, read_incline_file, record_pushes,
                                        run_push)
from phypush_data.real.franka_csv import FolderImport, ImportedPush, SkippedPush, import_folder, import_folders
from phypush_data.real.guards import GuardConfig, QualityIssue, check_push
from phypush_data.real.session import (DataQualityWarning, LoggingSession, LogStats, PushSummary, SessionConfig,
                                       make_labels)

__all__ = [
    "DataQualityWarning", "FolderImport", "GuardConfig", "ImportedPush", "LogStats", "LoggingSession", "PandaPyRobot",
    "PushMotion", "PushSummary", "PushTarget", "QualityIssue", "RecordResult", "RobotBackend", "RobotState",
    "SessionConfig", "SimRobot", "SimRobotConfig", "SkippedPush", "check_push", "import_folder", "import_folders",
    "make_labels", "read_incline_file", "record_pushes", "run_push",
]
