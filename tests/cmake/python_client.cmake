# The CLI tests in client_test run the ship_client binary.
if(TARGET client_test AND TARGET ship_client)
  add_dependencies(client_test ship_client)
endif()

# The shipctl Python package (client/python), label `python`:
#   python_package_install  a fresh venv (--system-site-packages, Debian's python3) in
#                           <build>/python-venv, `pip install --no-index --no-build-isolation`
#                           offline (tests/run_python_package_install.sh); the fixture every
#                           Python client test requires.
#   python_package_pytest   client/python/tests against the built ship_server, run from the
#                           build dir with the venv's python: the installed package is what
#                           imports (its stubs exist nowhere else).
# Both skip (77) when a prerequisite is missing, and fail under CI=true.
if(TARGET ship_server)
  add_test(NAME python_package_install
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_python_package_install.sh ${SHIPCTL_PYTHON_VENV}
      ${CMAKE_BINARY_DIR}/python-build ${PROJECT_SOURCE_DIR})
  set_tests_properties(python_package_install PROPERTIES LABELS python TIMEOUT 300
    SKIP_RETURN_CODE 77 FIXTURES_SETUP ${SHIPCTL_PYTHON_FIXTURE})
  add_test(NAME python_package_pytest
    COMMAND ${SHIPCTL_RUN_PYTHON} python -m pytest -p no:cacheprovider -q -rs
      --ship_server=$<TARGET_FILE:ship_server> ${PROJECT_SOURCE_DIR}/client/python/tests
    WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
  set_tests_properties(python_package_pytest PROPERTIES LABELS python TIMEOUT 300
    SKIP_RETURN_CODE 77 FIXTURES_REQUIRED ${SHIPCTL_PYTHON_FIXTURE}
    ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")

  # The paper example against a real ship_server: 60 s of the paper scenario,
  # 10 m off the path at rest, with shipctl.plant, through a Control stream
  # (tests/run_python_client_test.sh).
  set(run_python_client ${SHIPCTL_RUN_PYTHON}
    ${CMAKE_CURRENT_SOURCE_DIR}/run_python_client_test.sh $<TARGET_FILE:ship_server>
    ${PROJECT_SOURCE_DIR})
  # The server's default controller: runs, errors are printed and finite.
  add_test(NAME python_client_paper_plant
    COMMAND ${run_python_client} --duration_s=60)
  # With the EKF, the loop must have converged onto the path by t = 60 s
  # (the example exits 3 otherwise).
  add_test(NAME python_client_paper_plant_ekf
    COMMAND ${run_python_client} --duration_s=60 --observer=ekf
      --check_final_position_m=2 --check_final_heading_deg=5)
  set_tests_properties(python_client_paper_plant python_client_paper_plant_ekf
    PROPERTIES LABELS service TIMEOUT 300 SKIP_RETURN_CODE 77
    FIXTURES_REQUIRED ${SHIPCTL_PYTHON_FIXTURE})
endif()
