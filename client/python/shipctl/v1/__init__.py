"""shipctl.v1 messages and service stubs, generated from proto/shipctl/v1/*.proto when the
package is built (protoc --python_out, grpc_python_plugin): *_pb2.py, *_pb2_grpc.py."""
