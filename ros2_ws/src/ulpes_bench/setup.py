from setuptools import find_packages, setup

package_name = "ulpes_bench"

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
    description="ULPES-Sim's benchmarks (scripts/bench.py) and the README's tables of figures.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
