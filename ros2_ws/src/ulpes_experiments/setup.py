from setuptools import find_packages, setup

package_name = "ulpes_experiments"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="ULPES-Sim developers",
    maintainer_email="dev@ulpes-sim.invalid",
    description="Studies on the ULPES-Sim graph (runner, metrics, tables, figures) on Ray.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
