from setuptools import find_packages, setup

package_name = "ulpes_control"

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
    description="ULPES outer- and inner-loop controllers.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["outer_loop = ulpes_control.outer_loop_node:main",
                                      "inner_loop = ulpes_control.inner_loop_node:main"]},
)
