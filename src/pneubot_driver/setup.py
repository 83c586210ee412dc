from setuptools import setup

package_name = 'pneubot_driver'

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
    description=('Hardware driver of pneubot (Modbus/TCP analog I/O, ATI Net F/T RDT) and the safety module '
                 'shared with the simulator.'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'driver_node = pneubot_driver.driver_node:main',
            'calibrate = pneubot_driver.calibrate_cli:main',
        ],
    },
)
