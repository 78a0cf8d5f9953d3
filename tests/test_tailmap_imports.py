"""The tail map is read without protobuf or zenoh (it shares the flight-condition names with
the wire codec through flutterscope.ident.data, not through the codec)."""

import subprocess
import sys


def test_loading_the_tail_map_module_imports_neither_protobuf_nor_zenoh():
    script = (
        "import sys\n"
        "import flutterscope.adapters.tailmap\n"
        "print(sorted(name for name in sys.modules if name.split('.')[0] in "
        "('google', 'zenoh', 'flutterscope') and not name.startswith(('flutterscope.adapters', "
        "'flutterscope.ident', 'flutterscope.model')) and name != 'flutterscope'))\n"
    )
    output = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            check=True).stdout
    assert output.strip() == "[]"
