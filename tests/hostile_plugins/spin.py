"""Never returns."""


def extract(image):
    while True:
        pass
