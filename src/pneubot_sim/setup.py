from setuptools import setup

package_name = 'pneubot_sim'

setup(
    name=package_name,
    version='0.2.0',
    packages=[package_name],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='pneubot team',
    maintainer_email='team@pneubot.org',
    description=('Simulated pneubot and patient: pinocchio rigid-body plant, pneumatic cylinders and valves, '
                 'sensors; same topics as the driver.'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'sim_node = pneubot_sim.sim_node:main',
        ],
    },
)
