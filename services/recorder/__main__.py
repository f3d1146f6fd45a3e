import sys

from services.recorder.config import RecorderConfig
from services.recorder.node import RecorderNode

sys.exit(RecorderNode.main(RecorderConfig))
