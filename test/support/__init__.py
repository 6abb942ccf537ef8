"""What the test modules share: a test module imports from here (or from the protocol clients
``test/ros_graph_client.py`` and ``test/foxglove_client.py``), never from another test module or
from ``conftest.py`` - ``test/test_test_suite.py`` keeps it so."""
