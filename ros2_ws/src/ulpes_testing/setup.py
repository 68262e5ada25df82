from setuptools import find_packages, setup

package_name = "ulpes_testing"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/doc", ["doc/testing.md"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="ULPES-Sim developers",
    maintainer_email="dev@ulpes-sim.invalid",
    description="pytest plugin: headless integration tests of a user's controller on the "
                "ULPES-Sim graph (the run, the live graph, the bag, assertions, golden runs).",
    license="Apache-2.0",
    # pytest loads the plugin in every run inside the project's environment (``-p no:ulpes``
    # turns it off).
    entry_points={"pytest11": ["ulpes = ulpes_testing.plugin"]},
)
