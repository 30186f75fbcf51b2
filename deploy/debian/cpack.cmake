# The Debian package shipctl (CPack DEB): shipctl_<version>_amd64.deb.
#
#   cmake --preset release && cmake --build --preset release
#   (cd build-release && cpack)             # or: cmake --build build-release --target package
#
# It holds the runtime component of client/install.cmake (ship_server,
# ship_health_probe, ship_client, ship_sim, ship_identify; the scenarios and
# vessel profiles under /usr/share/shipctl/) and the component `debian` defined
# here: the systemd unit ship_server.service, its settings /etc/default/shipctl
# (a conffile), the copyright file and the changelogs. The maintainer scripts create the system
# user shipctl and handle the unit as dh_installsystemd would. Depends is
# computed by dpkg-shlibdeps from the binaries (plus adduser, for postinst).
# scripts/image-test.sh installs the package with apt on a bare Debian root
# filesystem and runs the unit's command line as its user.
#
# The `debian` component stays out of `cmake --install --component runtime`
# (what deploy/Dockerfile installs): a container has no systemd.
set(shipctl_debian_dir ${CMAKE_CURRENT_LIST_DIR})

# The unit and the copyright file go under the package prefix (/usr); the
# settings file under /etc whatever the prefix is. EXCLUDE_FROM_ALL: a plain
# `cmake --install build --prefix DIR` leaves them out (it would write the
# host's /etc); cpack installs the component by name.
install(FILES ${shipctl_debian_dir}/ship_server.service
  DESTINATION lib/systemd/system COMPONENT debian EXCLUDE_FROM_ALL)
install(FILES ${shipctl_debian_dir}/shipctl.default
  DESTINATION /etc/default RENAME shipctl COMPONENT debian EXCLUDE_FROM_ALL)
# changelog.gz: a Debian-format entry for this version (what a native package
# must have; dated now, or SOURCE_DATE_EPOCH), pointing at CHANGELOG.md.gz, the
# project's own. gzip -n: no name or time stamp in the archives.
string(TIMESTAMP shipctl_changelog_date "%a, %d %b %Y %H:%M:%S +0000" UTC)
configure_file(${shipctl_debian_dir}/changelog.in ${PROJECT_BINARY_DIR}/debian/changelog @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/CHANGELOG.md)
foreach(f ${PROJECT_BINARY_DIR}/debian/changelog ${PROJECT_SOURCE_DIR}/CHANGELOG.md)
  get_filename_component(name ${f} NAME)
  execute_process(COMMAND gzip -9nc ${f} OUTPUT_FILE ${PROJECT_BINARY_DIR}/debian/${name}.gz
    RESULT_VARIABLE shipctl_gzip_result)
  if(NOT shipctl_gzip_result EQUAL 0)
    message(FATAL_ERROR "gzip ${f} failed: ${shipctl_gzip_result}")
  endif()
endforeach()
install(FILES ${shipctl_debian_dir}/copyright ${PROJECT_BINARY_DIR}/debian/changelog.gz
  ${PROJECT_BINARY_DIR}/debian/CHANGELOG.md.gz
  DESTINATION ${CMAKE_INSTALL_DATAROOTDIR}/doc/shipctl COMPONENT debian EXCLUDE_FROM_ALL)

set(SHIPCTL_PACKAGE_MAINTAINER "shipctl maintainers <maintainers@shipctl.invalid>" CACHE STRING
  "Maintainer field of the Debian package (Name <address>)")
set(SHIPCTL_PACKAGE_HOMEPAGE "" CACHE STRING
  "Homepage field of the Debian package (URL; empty: no Homepage field)")

set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME shipctl)
set(CPACK_PACKAGE_VENDOR "The shipctl authors")
# The version comes from project(VERSION) in the top-level CMakeLists.txt.
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY
  "model predictive control of underactuated ships, as a gRPC service")
set(CPACK_DEBIAN_PACKAGE_DESCRIPTION
  "shipctl steers underactuated surface vessels along a path with model
predictive control (a linear time-varying MPC over the 3-DOF manoeuvring
model, a state and disturbance observer), served over gRPC.
.
This package contains ship_server (with the systemd unit ship_server.service,
run as the system user shipctl), the command-line client ship_client, the
health probe ship_health_probe, the closed-loop simulator ship_sim with its
scenarios and vessel profiles, and the system identification tool
ship_identify.")
set(CPACK_PACKAGE_CONTACT "${SHIPCTL_PACKAGE_MAINTAINER}")
set(CPACK_DEBIAN_PACKAGE_MAINTAINER "${SHIPCTL_PACKAGE_MAINTAINER}")
if(SHIPCTL_PACKAGE_HOMEPAGE)
  set(CPACK_DEBIAN_PACKAGE_HOMEPAGE "${SHIPCTL_PACKAGE_HOMEPAGE}")
endif()
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_RESOURCE_FILE_LICENSE ${PROJECT_SOURCE_DIR}/LICENSE)
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_STRIP_FILES ON)

# One package from two components: the runtime binaries and data, and the
# Debian-only files above.
set(CPACK_DEB_COMPONENT_INSTALL ON)
set(CPACK_COMPONENTS_ALL runtime debian)
set(CPACK_COMPONENTS_GROUPING ALL_COMPONENTS_IN_ONE)
set(CPACK_DEBIAN_PACKAGE_NAME shipctl)
# <name>_<version>_<arch>.deb: shipctl_0.1.0_amd64.deb (no Debian revision).
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_DEPENDS adduser)
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
  ${shipctl_debian_dir}/conffiles ${shipctl_debian_dir}/postinst
  ${shipctl_debian_dir}/prerm ${shipctl_debian_dir}/postrm)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)

include(CPack)
